"""The estimator firmware's own settings and their defaults, the one place they are set.

Run-time inputs of the firmware (estimator.firmware: the tail of its `params`), so a sweep or
a search varies them without a recompile and the C takes them at init; a controller TOML
sets them in its [estimator] table (controller.config). docs/DECISIONS.md sections 12, 13, 17.
"""
from __future__ import annotations

# Random-walk densities of the slip-aware filter: the gyro's offset b (rad/s/sqrt(s)), the
# mean longitudinal slip s and the lateral slip eta' (m/s/sqrt(s)), and the rate of s
# (m/s^2/sqrt(s)); DECISIONS sections 13 and 19.
Q_BIAS = 1e-4
Q_SLIP = 0.01
Q_LATERAL = 0.003
Q_SLIP_RATE = 0.5
SETTINGS: dict[str, float] = {
    "q_bias": Q_BIAS,
    "q_slip": Q_SLIP,
    "q_lateral": Q_LATERAL,
    "q_slip_rate": Q_SLIP_RATE,
    # The share of the EKF's correction the output predictor takes each sample, 0 < g <= 1:
    # 1 makes the present pose the EKF's pose moved by the inputs since (DECISIONS section 17).
    "output_gain": 1.0,
    # The critically damped wheel-speed observer's bandwidth (rad/s; DECISIONS section 12).
    "wheel_bandwidth": 80.0,
    # The innovation gate: a fix whose normalised innovation squared nu' S^-1 nu exceeds this
    # chi-square value is rejected (0: no gate). 30 is passed by a consistent filter's fix with
    # probability 1.4e-6 (3 degrees of freedom) or 3.1e-7 (2); DECISIONS, "Faults of the fixes".
    "innovation_gate": 30.0,
    # The way back after a long outage: the fix after this many consecutive rejections is not
    # gated but resets the position (and heading) to itself, as PX4's EKF2 does (0: never); the
    # gate is armed once this many fixes have been fused since the start or the last reset.
    "reset_after": 10.0,
}
UNITS = {"q_bias": "rad/s/sqrt(s)", "q_slip": "m/s/sqrt(s)", "q_lateral": "m/s/sqrt(s)", "q_slip_rate": "m/s^2/sqrt(s)",
         "output_gain": "", "wheel_bandwidth": "rad/s", "innovation_gate": "chi-square value", "reset_after": "fixes"}
