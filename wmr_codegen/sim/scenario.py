"""Scenarios (Section 4): target trajectory, slips (31), initial posture, plant options.

The slips, and the harmonic target, are time signals of the harmonic form
offset + rate t + cos cos(omega t) + sin sin(omega t): it covers the line (32), the curve
(34) and the slips (31), and its derivatives are exact, so nothing is parsed or evaluated
from the file. The target may instead be a path (sim.paths): waypoints, smoothed and timed
for the robot by `time_scenario`, or timed poses.

The closed loop takes the target as data: `Scenario.reference_stream` evaluates it once per
run at the controller's instants, and every executor reads that stream, so a new path needs
no recompilation. The slips stay compiled into the loop.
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


def packaged() -> tuple[str, ...]:
    """The names of the packaged scenarios: the paper's two examples and the paths (data/scenarios/*.toml)."""
    return tuple(sorted({*BUILTIN, *(p.stem for p in data_path("scenarios").glob("*.toml"))}))
_SIGNAL_KEYS = ("offset", "rate", "cos", "sin", "omega")
# Every number of a scenario is a length (m), a speed, an angle, a frequency or a
# torque; 1e6 in SI units is far beyond any robot, and keeps omega**2 and the
# products of the harmonic forms finite in double (docs/DECISIONS.md, "Input limits").
MAX_MAGNITUDE = 1e6
# m, [e_1, e_2]: the steady-state max|e| a run must stay within to be `ok` when its scenario
# states no `tracking_bound` of its own: the paper's Example 1 figure (docs/DECISIONS.md,
# "A run that does not track says so").
DEFAULT_TRACKING_BOUND = (0.025, 0.013)
# m: the loosest tracking bound accepted, wherever one is given. Beyond a metre the tracked point
# may be further off than the robot is long and the packaged paths' tightest corner (0.75 m) is
# wide: `ok` would say nothing (docs/DECISIONS.md, "Input limits found by the third fuzz").
MAX_TRACKING_BOUND = 1.0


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
class HarmonicTarget:
    """x_D and y_D as harmonic signals of time (the paper's (32) and (34)): SX expressions of t."""

    x: Signal
    y: Signal
    symbolic = "SX"

    def __iter__(self):
        return iter((self.x, self.y))

    def __getitem__(self, i: int) -> Signal:
        return (self.x, self.y)[i]

    def ref(self, t) -> ca.SX:
        return ca.vertcat(self.x.value(t), self.y.value(t), self.x.value(t, 1), self.y.value(t, 1))

    def ref_acc(self, t) -> ca.SX:
        return ca.vertcat(self.x.value(t, 2), self.y.value(t, 2))

    def values(self, t, order: int = 0) -> np.ndarray:
        """(2, n) at numpy times t (CasADi's arithmetic on DM, libm's sin and cos)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.array([np.asarray(s.value(t, order), dtype=float).ravel() * np.ones_like(t) for s in (self.x, self.y)])


@dataclass(frozen=True)
class Scenario:
    name: str
    duration: float
    steady_state_from: float
    initial_pose: tuple[float, float, float] | None  # None: on the path, at rest (time_scenario fills it in)
    initial_wheel_speeds: tuple[float, float]
    target: HarmonicTarget | object  # or a sim.paths target: WaypointPath (untimed) or TimedPath
    slip: tuple[Signal, Signal, Signal]  # gamma_R', gamma_L', eta'
    tau_max: float = 0.0
    tau_dist: tuple[float, float] = (0.0, 0.0)
    source: str = field(default="", compare=False)
    # m, [e_1, e_2]: within it the run tracks (wmr_codegen.sim.verdict); not part of the loop's code
    tracking_bound: tuple[float, float] = field(default=DEFAULT_TRACKING_BOUND, compare=False)

    def __post_init__(self):
        if isinstance(self.target, tuple):  # (Signal, Signal), as before targets had their own type
            object.__setattr__(self, "target", HarmonicTarget(*self.target))

    def replace(self, **changes) -> "Scenario":
        return dataclasses.replace(self, **changes)

    # The target -----------------------------------------------------------
    def ref(self, t):
        """[x_D, y_D, x_D', y_D'] at t, a CasADi expression (SX for harmonic targets, MX for paths)."""
        return self.target.ref(t)

    def ref_acc(self, t):
        return self.target.ref_acc(t)

    @property
    def symbolic(self) -> str:
        """The CasADi symbol type ref() takes: "SX", or "MX" (a path's B-spline)."""
        return "SX" if self._own_reference() else self.target.symbolic

    def _own_reference(self) -> bool:
        """A subclass that writes its own ref(t): its expressions, not the target's fields, are the target."""
        return type(self).ref is not Scenario.ref or type(self).ref_acc is not Scenario.ref_acc

    def target_values(self, t, order: int = 0) -> np.ndarray:
        """The target's position (order 0), velocity (1) or acceleration (2) at numpy times t: (2, n)."""
        if not self._own_reference():
            return self.target.values(t, order)
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ts = ca.SX.sym("t")
        expr = self.ref(ts)[2 * order : 2 * order + 2] if order < 2 else self.ref_acc(ts)
        return np.array(ca.Function("target", [ts], [expr]).map(t.size)(ca.DM(t).T), dtype=float).reshape(2, -1)

    def reference_stream(self, rate: float, n: int) -> np.ndarray:
        """[x_D, y_D, x_D', y_D'] at the controller's instants t_k = k dt, k = 0 .. n-1: (n, 4).

        The closed loop's reference input, the same for every run of a scenario. A harmonic target
        (or a subclass's own ref) is its SX expression of k dt evaluated by CasADi, the very
        operations the loop compiled in before it took the reference as data; a path is its
        spline evaluated by numpy at arange(n) dt."""
        dt = 1.0 / float(rate)
        if self.symbolic == "SX":
            k = ca.SX.sym("k")
            f = ca.Function("reference", [k], [self.ref(k * dt)])
            out = np.array(f.map(n)(ca.DM(np.arange(n, dtype=float)).T), dtype=float).reshape(4, n) if n else np.zeros((4, 0))
            return np.ascontiguousarray(out.T)
        t = np.arange(n) * dt
        return np.ascontiguousarray(np.vstack([self.target.values(t, 0), self.target.values(t, 1)]).T)

    def slip_values(self, t, order: int = 0) -> ca.SX:
        return ca.vertcat(*(s.value(t, order) for s in self.slip))

    def slip_digest(self) -> str:
        """SHA-256 of the slip signals as the loop compiles them in: the serialized SX of slip_values(t)
        and its rate, so that the cache key follows what the expressions are, not how they were written."""
        import hashlib

        t = ca.SX.sym("t")
        f = ca.Function("slips", [t], [self.slip_values(t), self.slip_values(t, 1)])
        return hashlib.sha256(f.serialize().encode()).hexdigest()

    def initial_state(self) -> list[float]:
        if self.initial_pose is None:
            raise ValueError(f"{self.source or self.name}: the initial pose is on the path; time the scenario first (time_scenario)")
        return [*self.initial_pose, *self.initial_wheel_speeds]


def _signal(value, file: str, key: str) -> Signal:
    sig = table(value, file, key, _SIGNAL_KEYS)
    check_keys(sig, _SIGNAL_KEYS, file, prefix=f"{key}.")
    return Signal(**{k: number(v, file, f"{key}.{k}", bound=MAX_MAGNITUDE) for k, v in sig.items()})


def _pair(value, n: int, file: str, key: str) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise InputError(file, key, f"must be a list of {n} numbers (got {value!r})")
    return tuple(number(v, file, key, bound=MAX_MAGNITUDE) for v in value)


def _target(value, f: str, base: Path):
    """The [target] table: the harmonic form ([target.x], [target.y]) or a path (sim.paths.target)."""
    from wmr_codegen.sim.paths.target import PATH_KEYS, load_path_target

    if isinstance(value, dict) and not {"x", "y"} & set(value) and set(PATH_KEYS) & set(value):
        return load_path_target(value, f, base)
    target = table(value, f, "target", ("x", "y"))
    check_keys(target, ("x", "y"), f, prefix="target.", required=("x", "y"))
    return HarmonicTarget(_signal(target["x"], f, "target.x"), _signal(target["y"], f, "target.y"))


def tracking_bound(value, file: str, key: str) -> tuple[float, float]:
    """A tracking bound: one number (m, both components) or [e_1, e_2], each positive and at most
    MAX_TRACKING_BOUND. The one rule of every tracking bound: the scenario's, the sweep spec's,
    the command line's (--tracking-bound) and the Python API's."""
    pair = list(value) if isinstance(value, (list, tuple)) else [value, value]
    if len(pair) != 2:
        raise InputError(file, key, f"is a bound in m or [e_1, e_2] (got {value!r})")
    e1, e2 = (number(v, file, key, positive=True) for v in pair)
    if max(e1, e2) > MAX_TRACKING_BOUND:
        raise InputError(file, key, f"must be at most {MAX_TRACKING_BOUND:g} m: beyond it a robot that does not follow the "
                                    f"path would count as tracking it (got {value!r})")
    return (e1, e2)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A packaged scenario by name (example1, example2, the paths of data/scenarios) or a TOML file."""
    text = str(name_or_path)
    path = data_path(f"scenarios/{text}.toml") if text in packaged() else Path(text)
    f = str(path)
    t = read_toml(path)
    check_keys(
        t, ("duration", "steady_state_from", "initial_pose", "initial_wheel_speeds", "target", "slip", "plant", "tracking_bound"),
        f, required=("duration", "target", "slip"),
    )
    target = _target(t["target"], f, path.parent)
    if "initial_pose" not in t and isinstance(target, HarmonicTarget):
        raise InputError(f, "initial_pose", "missing (a path's target may leave it out: the robot then starts on it)")
    # The sample count (duration x rate) is checked against its limit by the command
    # that runs the scenario (wmr_codegen.sim.limits); here only the number itself.
    duration = number(t["duration"], f, "duration", positive=True)
    ss = number(t.get("steady_state_from", duration / 2), f, "steady_state_from", nonnegative=True)
    if ss >= duration:
        raise InputError(f, "steady_state_from", f"must be before the end of the run ({duration} s)")
    slip = table(t["slip"], f, "slip", ("gamma_R", "gamma_L", "eta"))
    check_keys(slip, ("gamma_R", "gamma_L", "eta"), f, prefix="slip.")
    plant = table(t.get("plant", {}), f, "plant", ("tau_max", "tau_dist"))
    check_keys(plant, ("tau_max", "tau_dist"), f, prefix="plant.")
    return Scenario(
        name=path.stem,
        duration=duration,
        steady_state_from=ss,
        initial_pose=_pair(t["initial_pose"], 3, f, "initial_pose") if "initial_pose" in t else None,
        initial_wheel_speeds=_pair(t.get("initial_wheel_speeds", [0.0, 0.0]), 2, f, "initial_wheel_speeds"),
        target=target,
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
    vx, vy = scenario.target_values(t, 1)
    return float(np.max(np.hypot(vx, vy)))


def top_speed(params: dict[str, float], v_max: float) -> float:
    """The fastest the tracked point P (c ahead of M) moves with no wheel above v_max, without slip.

    |P'|^2 = theta'^2 + c^2 omega^2 with theta' = r (u + w)/2 and omega = r (u - w)/(2b) for wheel
    speeds |u|, |w| <= v_max; it is convex, so largest at a corner: r v_max max(1, c/b).
    """
    return params["r"] * v_max * max(1.0, params["c"] / params["b"])


def check_reachable(scenario: Scenario, params: dict[str, float], config, rate: float,
                    top_speed_from: tuple[str, str] | None = None) -> None:
    """Refuse a target that moves faster, in the steady-state window, than the controller's
    wheel-speed bound `guard.v_max` lets the robot follow (docs/DECISIONS.md, section 8).
    Without a bound (v_max = 0) there is nothing to compare with.

    top_speed_from: (file, key) of the robot's motor_top_speed when v_max derives from it
    (wmr_codegen.controller.robot.robot_config): the error then names the robot's file and key, not
    the scenario's target, since it is the motor that is too slow for the scenario."""
    if config.v_max <= 0:
        return
    peak, top = peak_target_speed(scenario, rate), top_speed(params, config.v_max)
    if peak > top and top_speed_from is not None:
        from wmr_codegen.unmodeled import V_MAX_MARGIN

        file, key = top_speed_from
        need = config.v_max * peak / top / V_MAX_MARGIN
        raise InputError(
            file, key,
            f"too slow for {scenario.name}: the controller's wheel-speed bound v_max = {V_MAX_MARGIN:g} x "
            f"{config.v_max / V_MAX_MARGIN:g} = {config.v_max:g} rad/s lets the tracked point move at {top:.3g} m/s at "
            f"most, and its target moves at up to {peak:.3g} m/s in the steady-state window (t >= "
            f"{scenario.steady_state_from:g} s); a motor_top_speed of at least {need:.4g} rad/s is needed",
        )
    if peak > top:
        raise InputError(
            scenario.source or scenario.name, "target",
            f"moves at up to {peak:.3g} m/s in the steady-state window (t >= {scenario.steady_state_from:g} s), "
            f"faster than the robot can follow: the wheel-speed bound v_max = {config.v_max:g} rad/s lets the "
            f"tracked point move at {top:.3g} m/s at most (r = {params['r']:g} m, c = {params['c']:g} m, "
            f"b = {params['b']:g} m); slow the target down or raise v_max",
        )


def time_scenario(scenario: Scenario, model, config) -> Scenario:
    """The scenario with its target ready for a run of `model` under `config` (sim.paths).

    Waypoints are smoothed and timed by the speed profile the robot's ratings allow
    (paths.profile.robot_ratings: for now guard.v_max and the scenario's tau_max, so apply a
    --tau-max before this) over the scenario's duration; a path without an initial pose starts
    the robot on it at rest, P on the path's start and heading along it. Harmonic targets pass."""
    from wmr_codegen.sim.paths.profile import path_limits, robot_ratings
    from wmr_codegen.sim.paths.spline import TimedPath
    from wmr_codegen.sim.paths.target import WaypointPath, time_waypoints

    target, f = scenario.target, scenario.source or scenario.name
    if isinstance(target, WaypointPath):
        if scenario.tau_max <= 0:
            raise InputError(f, "plant.tau_max", "a waypoint path is timed by the acceleration the torque limit allows: give "
                             "the scenario a limit (plant.tau_max) or the run one (--tau-max)")
        limits = path_limits(robot_ratings(model.params, config, scenario.tau_max), model.params, model.M(), target.speed)
        try:
            target = time_waypoints(target, limits, scenario.duration)
        except ValueError as exc:
            raise InputError(target.source or f, "target", str(exc)) from None
        scenario = scenario.replace(target=target)
    if isinstance(target, TimedPath) and target.horizon < scenario.duration:
        raise InputError(target.origin or f, None, f"its timed poses end at t = {target.horizon:g} s, before the run does "
                         f"({scenario.duration:g} s): shorten the run (duration, --duration) or extend the poses")
    if scenario.initial_pose is None:
        p0, heading = target.start()
        c = float(model.params["c"])
        pose = (float(p0[0] - c * np.cos(heading)), float(p0[1] - c * np.sin(heading)), heading)
        scenario = scenario.replace(initial_pose=pose)
    return scenario


def status_bound_of(tracking_bound, success: dict) -> tuple[float, float]:
    """`tracking_bound`, else the [success] max_abs_e at most MAX_TRACKING_BOUND: success is the spec's own
    criterion (any error it likes), but `ok` never means more than a tracking bound may."""
    if tracking_bound is not None:
        return (float(tracking_bound[0]), float(tracking_bound[1]))
    return tuple(min(float(success.get(k, success["max_abs_e"])), MAX_TRACKING_BOUND) for k in ("max_abs_e", "max_abs_e_2"))
