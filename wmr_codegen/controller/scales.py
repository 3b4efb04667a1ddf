"""The controller's numbers in units that carry over between robots, and their resolution.

A normalized key `X_rel` of the controller configuration stands for the absolute value
X = X_rel x (the unit of X), the unit being one of the robot's own scales:

  Omega   rad/s      the rated top wheel speed (wmr_codegen.ratings top_speed)
  T       N m        the torque scale: min(torque_limit, inertia_rate x M1 x Omega), the drive's
                     limit, or less on a robot whose light mode of (5) needs less to reach top speed
                     in 1/inertia_rate seconds
  T/Omega N m s/rad  a torque per wheel speed: the slope of a drive's torque-speed line
  r       m          the wheel radius

so that a wheel speed is a share of the top speed, a torque a share of the torque scale, and a
gain from wheel speed to torque a share of T/Omega. Bandwidths (1/s), the sample-rate cap
rho M1/dt, the damping -w_d M s and the kinematic loop (metres and metres per second of the
task) carry over as they are. `resolve` turns a configuration with normalized keys into the
absolute one that the laws (controller/core.py) and the C export use; docs/DECISIONS.md,
"Any robot: the controller in the robot's own units", gives each rule and its Table 1 value.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# normalized key -> (absolute field, unit): "speed" Omega, "torque" T, "gain" T/Omega,
# "fractional" T/Omega^alpha (the K of sgn^alpha), "radius" r.
RULES: dict[str, tuple[str, str]] = {
    "v_max_rel": ("v_max", "speed"),
    "kappa_rel": ("kappa", "speed"),
    "input_scale_rel": ("input_scale", "input"),  # speeds x Omega, accelerations x Omega (per second)
    "K_rel": ("K", "fractional"),
    "P_rel": ("P", "gain"),
    "gamma_hat_0_rel": ("gamma_hat_0", "torque"),
    "layer_gain_max_rel": ("layer_gain_max", "gain"),
    "damping_max_rel": ("damping_max", "torque"),
    "Q_rel": ("Q", "gain"),
    "W0_low_rel": ("W0_low", "torque"),
    "W0_high_rel": ("W0_high", "torque"),
    "gamma_hat_max_rel": ("gamma_hat_max", "torque"),
    "W_max_rel": ("W_max", "torque"),
    "mu_rel": ("mu", "radius"),
}
VECTORS = {"K_rel": 2, "input_scale_rel": 6}
# The scales section: the one number that sets the torque scale besides the ratings.
SCALE_KEYS = ("inertia_rate",)
UNITS_TEXT = {"speed": "x top_speed", "input": "x top_speed (speeds; accelerations per second)", "fractional":
              "x T/top_speed^alpha", "gain": "x T/top_speed", "torque": "x T", "radius": "x r"}


@dataclass(frozen=True)
class RobotScales:
    """The scales of one robot that the normalized keys are in: Omega, T and r (and M1, for T)."""

    top_speed: float  # Omega, rad/s
    torque: float  # T, N m
    r: float  # m
    M1: float  # kg m^2, lambda_min(M) of (5)

    def unit(self, kind: str, alpha: float) -> float | np.ndarray:
        om, t = self.top_speed, self.torque
        return {"speed": om, "input": np.full(6, om), "fractional": t / om**alpha, "gain": t / om,
                "torque": t, "radius": self.r}[kind]


def robot_scales(M: np.ndarray, r: float, top_speed: float, torque_limit: float, inertia_rate: float) -> RobotScales:
    """Omega, T and r of a robot with inertia M of (5), wheel radius r and these ratings.

    T = min(torque_limit, inertia_rate M1 Omega): with inertia_rate = 0 (no such bound) T is the
    torque limit."""
    M1 = float(np.linalg.eigvalsh(np.asarray(M, dtype=float)).min())
    torque = float(torque_limit)
    if inertia_rate > 0:
        torque = min(torque, inertia_rate * M1 * float(top_speed))
    return RobotScales(float(top_speed), torque, float(r), M1)


def absolute_values(relative: dict[str, object], scales: RobotScales, alpha: float) -> dict[str, object]:
    """{absolute field: value} of the normalized keys in `relative` on this robot."""
    out: dict[str, object] = {}
    for key, value in relative.items():
        if key in SCALE_KEYS:
            continue
        field, kind = RULES[key]
        unit = scales.unit(kind, alpha)
        if key in VECTORS:
            out[field] = tuple(float(v) * float(u) for v, u in zip(value, np.broadcast_to(unit, (VECTORS[key],))))
        else:
            out[field] = float(value) * float(unit)
    return out
