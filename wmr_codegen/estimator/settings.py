"""The estimator firmware's own settings and their defaults, the one place they are set.

Run-time inputs of the firmware (estimator.firmware: the tail of its `params`), so a sweep or
a search varies them without a recompile and the C takes them at init; a controller TOML
sets them in its [estimator] table (controller.config). docs/DECISIONS.md sections 12, 13, 17.
"""
from __future__ import annotations

from wmr_codegen.errors import InputError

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

# The wheel-speed observer of estimator.firmware steps each encoder angle q with a = wheel_bandwidth x dt:
#   phi+ = phi + dt w + 2 a (q - phi),   w+ = w + (a^2 / dt) (q - phi).
# Its error (e_phi, dt e_w) evolves by [[1 - 2a, 1], [-a^2, 1]], whose characteristic polynomial is
# (lambda - (1 - a))^2: a double pole at 1 - a, stable iff 0 < a < 2 (deadbeat at a = 1). At a >= 2
# the error grows every sample, (a - 1)^k, and the loop goes non-finite (DECISIONS, "Input limits
# found by the third fuzz").
MAX_WHEEL_BANDWIDTH_DT = 2.0


def check_wheel_bandwidth(bandwidth: float, rate: float, file: str, rate_from: str) -> None:
    """Refuse a wheel_bandwidth the observer is unstable with at `rate` (Hz), naming the controller
    TOML `file` and the key; rate_from says where the rate came from ("--rate", "the default")."""
    a = bandwidth / rate
    if not a < MAX_WHEEL_BANDWIDTH_DT:
        raise InputError(file, "estimator.wheel_bandwidth",
                         f"{bandwidth:g} rad/s at {rate:g} Hz ({rate_from}) makes the wheel-speed observer unstable: its "
                         f"double pole 1 - wheel_bandwidth/rate = {1 - a:.3g} must lie inside the unit circle, so "
                         f"wheel_bandwidth < {MAX_WHEEL_BANDWIDTH_DT:g} x rate = {MAX_WHEEL_BANDWIDTH_DT * rate:g} rad/s "
                         f"({rate:g} rad/s is deadbeat)")
