"""The robot's ratings: the limits of its drives that the controller may know.

Two keys of the robot's table, apart from the paper's Table 1 (which the derivation reads) and
from the plant-only keys of wmr_codegen.unmodeled (which only the simulated plant sees):

  top_speed      rad/s  the top wheel speed of each drive (its no-load speed); the controller
                        keeps every wheel command within guard.speed_share of it
  torque_limit   N m    the peak torque each drive gives its wheel; the plant's actuator limit
                        (simulate's --tau-max defaults to it) and the controller's torque budget

The controller configuration's normalized keys are in units of these ratings and of M of (5)
(wmr_codegen.controller.scales), so one configuration serves every robot.

A table written before the ratings existed keeps working: a table (or a run, a sweep) with the
plant key motor_top_speed keeps the wheel-speed bound the old rule gave (0.9 x motor_top_speed: its
speed scale is the one that gives it), and one without it or top_speed gets Table 1's rating; without torque_limit the plant has
no limit unless a run sets one, and the controller budgets Table 1's 30 N m (LEGACY).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

from wmr_codegen.errors import InputError
from wmr_codegen.tomlio import MIN_MAGNITUDE, number

if TYPE_CHECKING:
    from wmr_codegen.controller.config import ControllerConfig

# (key, unit, what it measures, upper bound of the magnitude)
SPEC: tuple[tuple[str, str, str, float], ...] = (
    ("top_speed", "rad/s", "the top wheel speed of each drive (no-load)", 1e6),
    ("torque_limit", "N m", "the peak torque of each drive at its wheel", 1e6),
)
KEYS: tuple[str, ...] = tuple(k for k, *_ in SPEC)
UNITS: dict[str, str] = {k: u for k, u, *_ in SPEC}
MEANING: dict[str, str] = {k: m for k, _, m, _ in SPEC}
# The smallest rating: the parameters' MIN_MAGNITUDE, the box in which no term of the model (nor
# the controller's scales, products of a few of them) underflows a double; a torque_limit of 1e-300
# made the run's torque budget 1e-300 N m and its refusal blame the scenario.
MIN_RATING = MIN_MAGNITUDE
# Table 1's ratings (data/table1.toml): the values a table without ratings is given.
LEGACY = {"top_speed": 20.0, "torque_limit": 30.0}
# The wheel-speed bound the plant key motor_top_speed used to give: 0.9 x it (unmodeled.V_MAX_MARGIN).
LEGACY_SPEED_MARGIN = 0.9


@dataclass(frozen=True)
class Ratings:
    """A robot's ratings as its table gives them (None: not rated), and an old table's motor_top_speed."""

    top_speed: float | None = None
    torque_limit: float | None = None
    motor_top_speed: float = 0.0  # the plant key, for a table without top_speed (see the module docstring)

    @property
    def plant_torque_limit(self) -> float:
        """The actuator limit a run gets when it sets none: the rated limit, or 0 (none) without one."""
        return self.torque_limit or 0.0

    def speed_scale(self, speed_share: float) -> float:
        """The top speed the controller scales with: the rating, or the legacy fill-in."""
        if self.motor_top_speed:  # the plant key sets the bound as it always did (0.9 x it)
            return LEGACY_SPEED_MARGIN * self.motor_top_speed / speed_share
        if self.top_speed:
            return self.top_speed
        return LEGACY["top_speed"]

    @property
    def torque(self) -> float:
        """The torque limit the controller budgets: the rating, or Table 1's."""
        return self.torque_limit or LEGACY["torque_limit"]

    def recorded(self) -> dict[str, float]:
        """The ratings the table gave, for manifest.json (empty for a table without ratings)."""
        return {k: v for k, v in (("top_speed", self.top_speed), ("torque_limit", self.torque_limit)) if v}


def validate_ratings(table: Mapping[str, object], source: str, prefix: str = "") -> dict[str, float]:
    """The rating keys present in `table` (others are ignored), checked: finite, positive, in range.
    Each error names source, prefix + key, what the key measures and the reason (InputError, exit 2)."""
    out: dict[str, float] = {}
    for key, unit, meaning, bound in SPEC:
        if key in table:
            try:
                out[key] = number(table[key], source, key, positive=True, bound=bound)
                if out[key] < MIN_RATING:
                    raise InputError(source, key, f"must be at least {MIN_RATING:g} (got {table[key]!r})")
            except InputError as exc:
                raise InputError(source, prefix + key, f"{exc.reason} ({meaning}, in {unit})") from None
    return out


def ratings_of(given: Mapping[str, float] | None, unmodeled: Mapping[str, float] | None = None) -> Ratings:
    """The Ratings of a table's rating keys and plant keys (either may be None)."""
    given = given or {}
    return Ratings(given.get("top_speed"), given.get("torque_limit"), float((unmodeled or {}).get("motor_top_speed", 0.0)))


def describe(r: Ratings) -> str:
    """One line: the ratings with their units, or that the robot has none."""
    items = [f"{k} = {v:g} {UNITS[k]}" for k, v in r.recorded().items()]
    return ", ".join(items) if items else "none (Table 1's scales)"


@dataclass(frozen=True)
class Limits:
    """The robot's limits a run is judged against: wheel speed (rad/s) and torque (N m), 0 = none."""

    wheel_speed: float
    torque: float


def robot_limits(config: ControllerConfig, tau_max: float) -> Limits:
    """The wheel-speed bound and the torque limit of a run: the controller configuration's
    guard.v_max (which controller.robot.robot_config derives from the robot's motor_top_speed when the
    table has one) and the plant's actuator limit (--tau-max, or the scenario's plant.tau_max).

    The one place that says where the robot's ratings come from: the verdict, the in-loop share
    of capped samples and the feasibility check before a run all take them from here."""
    return Limits(float(config.v_max), float(tau_max))
