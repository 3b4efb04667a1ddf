"""Scenarios (Section 4): target trajectory, slips (31), initial posture, plant options.

Every time signal is a harmonic form offset + rate t + cos cos(omega t) + sin sin(omega t):
it covers the line (32), the curve (34) and the slips (31), and its derivatives are
exact, so nothing is parsed or evaluated from the file.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from wmr_codegen.controller.config import data_path
from wmr_codegen.errors import InputError
from wmr_codegen.tomlio import check_keys, number, read_toml, table

BUILTIN = ("example1", "example2")
_SIGNAL_KEYS = ("offset", "rate", "cos", "sin", "omega")
# Every number of a scenario is a length (m), a speed, an angle, a frequency or a
# torque; 1e6 in SI units is far beyond any robot, and keeps omega**2 and the
# products of the harmonic forms finite in double (docs/DECISIONS.md, "Input limits").
MAX_MAGNITUDE = 1e6
# m, [e_1, e_2]: the steady-state max|e| a run must stay within to be `ok` when its scenario
# states no `tracking_bound` of its own: the paper's Example 1 figure (docs/DECISIONS.md,
# "A run that does not track says so").
DEFAULT_TRACKING_BOUND = (0.025, 0.013)


@dataclass(frozen=True)
class Signal:
    """offset + rate t + cos cos(omega t) + sin sin(omega t)."""

    offset: float = 0.0
    rate: float = 0.0
    cos: float = 0.0
    sin: float = 0.0
    omega: float = 0.0

    def value(self, t, order: int = 0):
        """The signal (order 0) or its first or second time derivative, CasADi or float."""
        w = self.omega
        ct, st = ca.cos(w * t), ca.sin(w * t)
        if order == 0:
            return self.offset + self.rate * t + self.cos * ct + self.sin * st
        if order == 1:
            return self.rate - self.cos * w * st + self.sin * w * ct
        return -(w**2) * (self.cos * ct + self.sin * st)


@dataclass(frozen=True)
class Scenario:
    name: str
    duration: float
    steady_state_from: float
    initial_pose: tuple[float, float, float]
    initial_wheel_speeds: tuple[float, float]
    target: tuple[Signal, Signal]
    slip: tuple[Signal, Signal, Signal]  # gamma_R', gamma_L', eta'
    tau_max: float = 0.0
    tau_dist: tuple[float, float] = (0.0, 0.0)
    source: str = field(default="", compare=False)
    # m, [e_1, e_2]: within it the run tracks (wmr_codegen.sim.verdict); not part of the loop's code
    tracking_bound: tuple[float, float] = field(default=DEFAULT_TRACKING_BOUND, compare=False)

    def replace(self, **changes) -> "Scenario":
        return dataclasses.replace(self, **changes)

    # CasADi expressions of time -----------------------------------------
    def ref(self, t) -> ca.SX:
        """[x_D, y_D, x_D', y_D'] at t."""
        x, y = self.target
        return ca.vertcat(x.value(t), y.value(t), x.value(t, 1), y.value(t, 1))

    def ref_acc(self, t) -> ca.SX:
        x, y = self.target
        return ca.vertcat(x.value(t, 2), y.value(t, 2))

    def slip_values(self, t, order: int = 0) -> ca.SX:
        return ca.vertcat(*(s.value(t, order) for s in self.slip))

    def initial_state(self) -> list[float]:
        return [*self.initial_pose, *self.initial_wheel_speeds]


def _signal(value, file: str, key: str) -> Signal:
    sig = table(value, file, key, _SIGNAL_KEYS)
    check_keys(sig, _SIGNAL_KEYS, file, prefix=f"{key}.")
    return Signal(**{k: number(v, file, f"{key}.{k}", bound=MAX_MAGNITUDE) for k, v in sig.items()})


def _pair(value, n: int, file: str, key: str) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise InputError(file, key, f"must be a list of {n} numbers (got {value!r})")
    return tuple(number(v, file, key, bound=MAX_MAGNITUDE) for v in value)


def tracking_bound(value, file: str, key: str) -> tuple[float, float]:
    """A tracking bound: one number (m, both components) or [e_1, e_2], each positive."""
    pair = value if isinstance(value, list) else [value, value]
    if len(pair) != 2:
        raise InputError(file, key, f"is a bound in m or [e_1, e_2] (got {value!r})")
    e1, e2 = (number(v, file, key, positive=True, bound=MAX_MAGNITUDE) for v in pair)
    return (e1, e2)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name (example1, example2) or a TOML file."""
    text = str(name_or_path)
    path = data_path(f"scenarios/{text}.toml") if text in BUILTIN else Path(text)
    f = str(path)
    t = read_toml(path)
    check_keys(
        t, ("duration", "steady_state_from", "initial_pose", "initial_wheel_speeds", "target", "slip", "plant", "tracking_bound"),
        f, required=("duration", "initial_pose", "target", "slip"),
    )
    # The sample count (duration x rate) is checked against its limit by the command
    # that runs the scenario (wmr_codegen.sim.limits); here only the number itself.
    duration = number(t["duration"], f, "duration", positive=True)
    ss = number(t.get("steady_state_from", duration / 2), f, "steady_state_from", nonnegative=True)
    if ss >= duration:
        raise InputError(f, "steady_state_from", f"must be before the end of the run ({duration} s)")
    target = table(t["target"], f, "target", ("x", "y"))
    check_keys(target, ("x", "y"), f, prefix="target.", required=("x", "y"))
    slip = table(t["slip"], f, "slip", ("gamma_R", "gamma_L", "eta"))
    check_keys(slip, ("gamma_R", "gamma_L", "eta"), f, prefix="slip.")
    plant = table(t.get("plant", {}), f, "plant", ("tau_max", "tau_dist"))
    check_keys(plant, ("tau_max", "tau_dist"), f, prefix="plant.")
    return Scenario(
        name=path.stem,
        duration=duration,
        steady_state_from=ss,
        initial_pose=_pair(t["initial_pose"], 3, f, "initial_pose"),
        initial_wheel_speeds=_pair(t.get("initial_wheel_speeds", [0.0, 0.0]), 2, f, "initial_wheel_speeds"),
        target=(_signal(target["x"], f, "target.x"), _signal(target["y"], f, "target.y")),
        slip=tuple(_signal(slip.get(k, {}), f, f"slip.{k}") for k in ("gamma_R", "gamma_L", "eta")),
        tau_max=number(plant.get("tau_max", 0.0), f, "plant.tau_max", nonnegative=True, bound=MAX_MAGNITUDE),
        tau_dist=_pair(plant.get("tau_dist", [0.0, 0.0]), 2, f, "plant.tau_dist"),
        source=f,
        tracking_bound=tracking_bound(t["tracking_bound"], f, "tracking_bound") if "tracking_bound" in t else DEFAULT_TRACKING_BOUND,
    )


# The target's speed is sampled at the controller's instants of the steady-state window, at most this many.
_SPEED_SAMPLES = 100_001


def peak_target_speed(scenario: Scenario, rate: float) -> float:
    """The target's largest speed |p_D'| (m/s) at the samples of the steady-state window."""
    t0, t1 = scenario.steady_state_from, scenario.duration
    t = np.linspace(t0, t1, int(min(max((t1 - t0) * rate, 1.0), _SPEED_SAMPLES - 1)) + 1)
    vx, vy = (np.array(s.value(t, 1), dtype=float).ravel() for s in scenario.target)
    return float(np.max(np.hypot(vx, vy)))


def top_speed(params: dict[str, float], v_max: float) -> float:
    """The fastest the tracked point P (c ahead of M) moves with no wheel above v_max, without slip.

    |P'|^2 = theta'^2 + c^2 omega^2 with theta' = r (u + w)/2 and omega = r (u - w)/(2b) for wheel
    speeds |u|, |w| <= v_max; it is convex, so largest at a corner: r v_max max(1, c/b).
    """
    return params["r"] * v_max * max(1.0, params["c"] / params["b"])


def check_reachable(scenario: Scenario, params: dict[str, float], config, rate: float) -> None:
    """Refuse a target that moves faster, in the steady-state window, than the controller's
    wheel-speed bound `guard.v_max` lets the robot follow (docs/DECISIONS.md, section 8).
    Without a bound (v_max = 0) there is nothing to compare with."""
    if config.v_max <= 0:
        return
    peak, top = peak_target_speed(scenario, rate), top_speed(params, config.v_max)
    if peak > top:
        raise InputError(
            scenario.source or scenario.name, "target",
            f"moves at up to {peak:.3g} m/s in the steady-state window (t >= {scenario.steady_state_from:g} s), "
            f"faster than the robot can follow: the wheel-speed bound v_max = {config.v_max:g} rad/s lets the "
            f"tracked point move at {top:.3g} m/s at most (r = {params['r']:g} m, c = {params['c']:g} m, "
            f"b = {params['b']:g} m); slow the target down or raise v_max",
        )
