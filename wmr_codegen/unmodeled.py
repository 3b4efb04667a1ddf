"""What the plant has and the controller's model does not: optional keys of the robot's table.

Every key is optional; a missing key is today's ideal robot (the value 0, "none"). They are
plant-only: the derivation (and so the controller's nominal M, B of (5)) never sees them. In the
closed loop they are run-time inputs (theta), so a sweep varies them without recompiling
(docs/DECISIONS.md, section 15):

  friction_coulomb_R, _L   N m        Coulomb friction on each wheel's rotation, tau_c tanh(phi'/EPS)
  friction_viscous_R, _L   N m s/rad  viscous friction on each wheel's rotation, b phi'
  payload_mass             kg         a payload fixed to the platform (payload_M/B/tau_slip of derive/)
  payload_inertia          kg m^2     about the payload's own centre of mass
  payload_dx, payload_dy   m          its centre of mass ahead of / to the left of G
  motor_lag                s          first-order torque lag between the clip and the wheel (0 = none)
  motor_torque_rate        N m/s      torque-rate limit of the motor (0 = none)
  motor_top_speed          rad/s      no-load top wheel speed: the torque available falls linearly to
                                      zero there (a voltage-limited DC drive); the controller's v_max
                                      derives from it (V_MAX_MARGIN)
"""
from __future__ import annotations

from collections.abc import Mapping

from wmr_codegen.errors import InputError
from wmr_codegen.tomlio import number

# (key, unit, may be negative, upper bound of the magnitude). The bounds keep every product of
# the plant finite and name a value no robot has as an error rather than a run.
SPEC: tuple[tuple[str, str, bool, float], ...] = (
    ("friction_coulomb_R", "N m", False, 1e6), ("friction_coulomb_L", "N m", False, 1e6),
    ("friction_viscous_R", "N m s/rad", False, 1e6), ("friction_viscous_L", "N m s/rad", False, 1e6),
    ("payload_mass", "kg", False, 1e6), ("payload_inertia", "kg m^2", False, 1e6),
    ("payload_dx", "m", True, 1e3), ("payload_dy", "m", True, 1e3),
    ("motor_lag", "s", False, 10.0), ("motor_torque_rate", "N m/s", False, 1e9),
    ("motor_top_speed", "rad/s", False, 1e6),
)
KEYS: tuple[str, ...] = tuple(k for k, *_ in SPEC)
UNITS: dict[str, str] = {k: u for k, u, *_ in SPEC}
NONE: dict[str, float] = {k: 0.0 for k in KEYS}  # today's ideal robot
# Smoothing speed of the Coulomb term tau_c tanh(phi'/EPS), rad/s: 99.5 % of tau_c at 3 EPS.
# Its largest slope tau_c/EPS over lambda_min(M) keeps RK4 at 1 kHz far inside its stability
# region (docs/DECISIONS.md, section 15).
FRICTION_EPS = 0.01
# The controller's wheel-speed bound v_max = V_MAX_MARGIN x motor_top_speed: at 0.9 of the top
# speed the linear torque-speed curve still leaves 10 % of the torque limit (section 15).
V_MAX_MARGIN = 0.9


def validate_unmodeled(table: Mapping[str, object], source: str) -> dict[str, float]:
    """The optional keys present in `table` (others are ignored), checked: finite, in range,
    non-negative except the payload's offsets, motor_top_speed positive. Each error names
    source, key and reason (InputError, exit 2 on the command line)."""
    out: dict[str, float] = {}
    for key, unit, signed, bound in SPEC:
        if key not in table:
            continue
        x = number(table[key], source, key, nonnegative=not signed, positive=key == "motor_top_speed", bound=bound)
        out[key] = x
    return out


def complete(values: Mapping[str, float] | None) -> dict[str, float]:
    """Every key, missing ones at their "none" value 0."""
    return {**NONE, **(values or {})}


def derived_v_max(top_speed: float) -> float:
    """The controller's wheel-speed bound on v_d for a motor whose top wheel speed is top_speed."""
    return V_MAX_MARGIN * float(top_speed)


def top_speed_source(values: Mapping[str, float] | None, file: str, key: str = "motor_top_speed") -> tuple[str, str] | None:
    """(file, key) that the controller's v_max derives from (controller.robot.robot_config), or None when `values`
    has no motor_top_speed (v_max is the configuration's): for errors that blame the speed bound."""
    return (file, key) if (values or {}).get("motor_top_speed") else None


def run_top_speed_source(values: Mapping[str, float] | None, file: str, model) -> tuple[str, str] | None:
    """top_speed_source of a run: its table's (`values` read from `file`), or None: the model's,
    which `generate` recorded in the directory's manifest.json under `unmodeled`."""
    if values is not None:
        return top_speed_source(values, file)
    from pathlib import Path

    return top_speed_source(model.unmodeled, str(Path(model.source) / "manifest.json"), "unmodeled.motor_top_speed")


def describe(values: Mapping[str, float]) -> str:
    """One line of the keys that are not "none", with their units."""
    items = [f"{k} = {v:g} {UNITS[k]}" for k, v in values.items() if v]
    return ", ".join(items) if items else "none (the ideal robot)"


def require_known(table: Mapping[str, object], source: str) -> None:
    """Refuse a key of this module that is mistyped in a sweep (vary.unmodeled): it names the allowed ones."""
    for key in table:
        if key not in KEYS:
            raise InputError(source, f"vary.unmodeled.{key}", f"unknown key (allowed: {', '.join(KEYS)})")
