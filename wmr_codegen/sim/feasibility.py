"""Feasibility before a run: can ANY controller bounded by the robot's limits track?

For perfect tracking the point P (c ahead of M) moves with the target: P' = p_D'. In body axes
P' = [vartheta, eta' + c omega] (M's velocity plus omega x c), so with u = R(theta) p_D' (11),

    vartheta = u_1,   omega = theta' = (u_2 - eta') / c,

and (4) (rows 1-2: vartheta +- b omega - r phi' = gamma') gives the wheel speeds the slips
demand, (1)-(3) solved for them:

    phi_R' = (u_1 + b omega - gamma_R') / r,   phi_L' = (u_1 - b omega - gamma_L') / r.

theta is the zero dynamics of this output; it is integrated (RK4, FEASIBILITY_STEP) and only
the steady-state window is judged, where its transient is over (its rate is |p_D'|/c, 1/s in
Example 1). Where |eta'| exceeds the target's speed (Example 1 above slip x1), it has no rest
point: the robot turns on and on, and what the wheels need depends on the phase the transient
left, which a controller can shape. So N_PHASES initial headings (the run's own and evenly
spaced others) are tried and the least demanding one is judged: infeasible means that no
heading trajectory keeps the wheels within their bounds, so no controller can track. Their derivatives are exact (u' = R p_D'' +
omega [u_2, -u_1], omega' = (u_2' - eta'')/c), and the torque the plant needs follows from (5)
with the payload's share and friction (the run's own plant, not the controller's model):

    tau = (M + dM) phi'' + (B + dB) phi' + tau_slip + dtau_slip + f(phi') + tau_dist.

A run is feasible when, over the steady-state window, no wheel needs more than SPEED_MARGIN times
the wheel-speed bound (V_MAX_MARGIN x motor_top_speed, the v_max the controller derives from
it, or the configuration's v_max without one) and no wheel needs more than TORQUE_MARGIN times the
torque available at its speed (tau_max, falling linearly to 0 at motor_top_speed when it drives
the wheel). docs/DECISIONS.md, section 15, states the margin and the runs that test it.
"""
from __future__ import annotations

import functools

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from wmr_codegen import unmodeled as um
from wmr_codegen.errors import InputError
from wmr_codegen.model import Model
from wmr_codegen.sim.scenario import Scenario

SPEED_MARGIN = 1.0  # of the wheel-speed bound (already 0.9 of the top speed): measured sharp (section 15)
TORQUE_MARGIN = 0.9  # of the torque available: headroom for the tracking loop's own corrections
N_PHASES = 8  # initial headings tried for the zero dynamics
FEASIBILITY_STEP = 0.01  # s, RK4 step of the heading's zero dynamics and the grid of the judgement


@dataclass(frozen=True)
class Feasibility:
    feasible: bool
    wheel_speed: float  # rad/s, the largest |phi'| tracking needs in the steady-state window
    speed_bound: float  # rad/s, inf without one
    torque_share: float  # the largest |tau| needed over the torque available (0 without a limit)

    @property
    def reason(self) -> str:
        if self.feasible:
            return "feasible"
        if self.wheel_speed > SPEED_MARGIN * self.speed_bound:
            return f"needs {self.wheel_speed:.3g} rad/s of a wheel, above {SPEED_MARGIN:g} x {self.speed_bound:.3g} rad/s"
        return f"needs {self.torque_share:.3g} of the torque available, above {TORQUE_MARGIN:g}"


def speed_bound(unmodeled: Mapping[str, float] | None, v_max: float) -> float:
    """The wheel-speed bound a controller works within: 0.9 x motor_top_speed, else v_max (0 = none)."""
    top = (unmodeled or {}).get("motor_top_speed", 0.0)
    bound = um.derived_v_max(top) if top else v_max
    return float(bound) if bound > 0 else float("inf")


def _signals(sc: Scenario, t: np.ndarray, order: int) -> np.ndarray:
    """The target's velocity (order 1) or acceleration (2), (2, n): a harmonic form's or a path's."""
    return sc.target_values(t, order)


def wheel_demand(sc: Scenario, params: Mapping[str, float], slip_scale: np.ndarray, theta0: np.ndarray,
                 t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(phi', phi'') the slips demand for perfect tracking, shape (2, runs, times), for runs that
    differ in slip scale and initial heading (arrays of one entry per run)."""
    r, b, c = params["r"], params["b"], params["c"]
    pd, pdd = _signals(sc, t, 1), _signals(sc, t, 2)  # (2, n)
    slip = np.array([np.asarray(s.value(t, 0), dtype=float).ravel() * np.ones_like(t) for s in sc.slip])  # (3, n)
    slip_d = np.array([np.asarray(s.value(t, 1), dtype=float).ravel() * np.ones_like(t) for s in sc.slip])
    k = np.asarray(slip_scale, dtype=float)[:, None]  # (runs, 1)
    h = t[1] - t[0]

    half = np.arange(2 * t.size + 1) * (h / 2)  # the RK4 stages' instants, exact
    pd_h = _signals(sc, half, 1)
    eta_h = np.asarray(sc.slip[2].value(half, 0), dtype=float).ravel() * np.ones_like(half)

    def omega(th: np.ndarray, j: int) -> np.ndarray:
        """theta' at the half-step instant j: (u_2 - eta')/c."""
        return (-np.sin(th) * pd_h[0, j] + np.cos(th) * pd_h[1, j] - k[:, 0] * eta_h[j]) / c

    theta = np.empty((k.shape[0], t.size))
    th = np.asarray(theta0, dtype=float).copy()
    for i in range(t.size):
        theta[:, i] = th
        k1 = omega(th, 2 * i)
        k2 = omega(th + h / 2 * k1, 2 * i + 1)
        k3 = omega(th + h / 2 * k2, 2 * i + 1)
        k4 = omega(th + h * k3, 2 * i + 2)
        th = th + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    cs, sn = np.cos(theta), np.sin(theta)
    u1, u2 = cs * pd[0] + sn * pd[1], -sn * pd[0] + cs * pd[1]
    g_r, g_l, eta = k * slip[0], k * slip[1], k * slip[2]
    w = (u2 - eta) / c
    a1, a2 = cs * pdd[0] + sn * pdd[1], -sn * pdd[0] + cs * pdd[1]
    u1d, u2d = a1 + w * u2, a2 - w * u1
    wd = (u2d - k * slip_d[2]) / c
    v = np.array([(u1 + b * w - g_r) / r, (u1 - b * w - g_l) / r])
    vd = np.array([(u1d + b * wd - k * slip_d[0]) / r, (u1d - b * wd - k * slip_d[1]) / r])
    return v, vd


@functools.lru_cache(maxsize=8)
def _mapped_torque_function(model: Model, n: int) -> ca.Function:
    """_torque_function(model) mapped over n columns, built once per (model, n)."""
    return _torque_function(model).map(n)


def _torque_function(model: Model) -> ca.Function:
    """tau(params, unmodeled, v, v', slip, slip_rate, tau_dist) of (5), payload and friction included."""
    from wmr_codegen.sim.plant import parametric_functions

    fns, keys = parametric_functions(model)
    p, u = ca.SX.sym("p", len(keys)), ca.SX.sym("u", len(um.KEYS))
    v, vd, s, sr, d = ca.SX.sym("v", 2), ca.SX.sym("vd", 2), ca.SX.sym("s", 3), ca.SX.sym("sr", 3), ca.SX.sym("d", 2)
    pay = u[4:8]
    fric = ca.vertcat(*(u[i] * ca.tanh(v[i] / um.FRICTION_EPS) + u[2 + i] * v[i] for i in range(2)))
    tau = (ca.mtimes(fns["M"](p) + fns["payload_M"](p, pay), vd) + ca.mtimes(fns["B"](p, v) + fns["payload_B"](p, v, pay), v)
           + fns["tau_slip"](p, v, s, sr) + fns["payload_tau_slip"](p, v, s, sr, pay) + fric + d)
    return ca.Function("tau_needed", [p, u, v, vd, s, sr, d], [tau])


def assess(sc: Scenario, model: Model, params: Sequence[Mapping[str, float]], slip_scale: Sequence[float],
           theta0: Sequence[float], tau_max: Sequence[float], tau_dist: Sequence[Sequence[float]],
           unmodeled: Sequence[Mapping[str, float]], v_max: float) -> list[Feasibility]:
    """The feasibility of each run (one entry per run in every sequence); see the module docstring.

    params: the plant's table of each run; unmodeled: its friction, payload and motor (missing = 0);
    v_max: the controller configuration's bound, used when a run's robot has no motor_top_speed.
    The robot's geometry (r, b, c) is the same for every run of a call."""
    n_runs = len(params)
    if n_runs == 0:
        return []
    step = min(FEASIBILITY_STEP, sc.duration / 4)  # a run shorter than 4 steps still gets a grid of them
    t = np.arange(0.0, sc.duration + step / 2, step)
    ss = t >= sc.steady_state_from
    geometry = {k: params[0][k] for k in ("r", "b", "c")}
    phases = np.asarray(theta0, float)[:, None] + 2 * np.pi * np.arange(N_PHASES) / N_PHASES  # (runs, phases)
    v, vd = wheel_demand(sc, geometry, np.repeat(np.asarray(slip_scale, float), N_PHASES), phases.ravel(), t)
    v, vd = v[:, :, ss].reshape(2, n_runs, N_PHASES, -1), vd[:, :, ss].reshape(2, n_runs, N_PHASES, -1)
    best = np.argmin(np.max(np.abs(v), axis=(0, 3)) if ss.any() else np.zeros((n_runs, N_PHASES)), axis=1)
    v, vd = v[:, np.arange(n_runs), best], vd[:, np.arange(n_runs), best]  # (2, runs, times): the least demanding phase
    ts = t[ss]
    slip = np.array([np.asarray(s.value(ts, 0), dtype=float).ravel() * np.ones_like(ts) for s in sc.slip])
    slip_d = np.array([np.asarray(s.value(ts, 1), dtype=float).ravel() * np.ones_like(ts) for s in sc.slip])
    n_t = ts.size
    keys = tuple(params[0])
    f = _mapped_torque_function(model, n_runs * n_t)
    cols = lambda per_run: np.repeat(np.asarray(per_run, float).reshape(n_runs, -1).T, n_t, axis=1)  # noqa: E731
    P = cols([[p[k] for k in keys] for p in params])
    U = cols([list(um.complete(u).values()) for u in unmodeled])
    k = np.repeat(np.asarray(slip_scale, float), n_t)
    S, SR = np.tile(slip, n_runs) * k, np.tile(slip_d, n_runs) * k
    D = cols([list(d) for d in tau_dist])
    V, VD = v.reshape(2, -1), vd.reshape(2, -1)
    tau = np.array(f(P, U, V, VD, S, SR, D)).reshape(2, n_runs, n_t)
    out = []
    for j in range(n_runs):
        bound = speed_bound(unmodeled[j], v_max)
        speed = float(np.max(np.abs(v[:, j]))) if n_t else 0.0
        share = 0.0
        if tau_max[j] > 0 and n_t:
            top = um.complete(unmodeled[j])["motor_top_speed"]
            drives = np.sign(tau[:, j]) * np.sign(v[:, j]) > 0
            avail = np.where(drives & (top > 0), tau_max[j] * (1 - np.abs(v[:, j]) / (top if top > 0 else 1.0)), tau_max[j])
            need = np.abs(tau[:, j])
            share = float(np.max(np.where(avail > 0, need / np.maximum(avail, 1e-300), np.where(need > 0, np.inf, 0.0))))
        ok = speed <= SPEED_MARGIN * bound and share <= TORQUE_MARGIN
        out.append(Feasibility(bool(ok), speed, bound, share))
    return out


_ONE: dict[tuple, Feasibility] = {}  # assess_one's verdicts within a process (the frontier asks the same one often)


def assess_one(sc: Scenario, model: Model, params: Mapping[str, float], slip_scale: float, tau_max: float,
               tau_dist: Sequence[float], unmodeled: Mapping[str, float] | None, v_max: float) -> Feasibility:
    """The feasibility of one run (assess for a single run from its own initial heading), computed
    once per process for the same inputs."""
    key = (sc, str(model.source), tuple(sorted(model.params.items())), tuple(sorted(params.items())), float(slip_scale),
           float(tau_max), tuple(map(float, tau_dist)), tuple(sorted((unmodeled or {}).items())), float(v_max))
    if key not in _ONE:
        if len(_ONE) > 4096:
            _ONE.clear()
        _ONE[key] = assess(sc, model, [dict(params)], [float(slip_scale)], [float(sc.initial_pose[2])], [float(tau_max)],
                           [tuple(float(v) for v in tau_dist)], [dict(unmodeled or {})], v_max)[0]
    return _ONE[key]


def refusal(verdict: Feasibility, sc: Scenario, slip_scale: float, speed_source: str, torque_source: str,
            option: str = "--allow-infeasible") -> InputError:
    """The one-line error of an infeasible run: what cannot be followed (the scenario's target under
    the slip), by how much, and where the limit it exceeds comes from (`speed_source`, `torque_source`:
    the configuration's or the robot's key and file, the option or the scenario's key; short)."""
    what = f"cannot be followed: perfect tracking under slip x{slip_scale:g} needs, at t >= {sc.steady_state_from:g} s, "
    if verdict.wheel_speed > SPEED_MARGIN * verdict.speed_bound:
        over = verdict.wheel_speed / (SPEED_MARGIN * verdict.speed_bound) - 1
        what += (f"{verdict.wheel_speed:.3g} rad/s of a wheel, {100 * over:.3g} % above the wheel-speed bound "
                 f"{verdict.speed_bound:.3g} rad/s ({speed_source})")
    else:
        over = verdict.torque_share / TORQUE_MARGIN - 1
        what += (f"{verdict.torque_share:.3g} of the torque available, {100 * over:.3g} % above the {TORQUE_MARGIN:g} "
                 f"a tracking loop may use ({torque_source})")
    return InputError(sc.source or sc.name, "target", f"{what}; {option} runs it anyway")


def limit_sources(unmodeled: Mapping[str, float] | None, robot_file: str | None, config_file: str | None,
                  torque_option: str | None, sc: Scenario) -> tuple[str, str]:
    """Where a run's wheel-speed bound and torque limit come from, for `refusal`: the robot's
    motor_top_speed (0.9 of it) or the configuration's guard.v_max; the option that set tau_max
    (`torque_option`, None: the scenario's plant.tau_max)."""
    from pathlib import Path

    if (unmodeled or {}).get("motor_top_speed"):
        speed = f"{um.V_MAX_MARGIN:g} x motor_top_speed of {Path(robot_file or 'the robot').name}"
    else:
        speed = f"guard.v_max of {Path(config_file).name if config_file else 'controller_smooth.toml'}"
    torque = torque_option or f"plant.tau_max of {Path(sc.source or sc.name).name}"
    return speed, torque


def rated_torque_source(model: Model) -> str:
    """The torque-limit source of a run whose limit is the robot's rating (no option, none in the
    scenario), for limit_sources' torque_option: the key of the model's manifest.json."""
    from pathlib import Path

    return f"ratings.torque_limit of {Path(model.source).name}/manifest.json"


def check_before_run(sc: Scenario, model: Model, config, *, params: Mapping[str, float] | None = None,
                     slip_scale: float = 1.0, unmodeled: Mapping[str, float] | None = None, allow: bool = False,
                     sources: tuple[str, str] = ("guard.v_max", "tau_max"), option: str = "--allow-infeasible") -> Feasibility:
    """Assess one run before it runs (sc: the scenario as the run sees it: its tau_max, tau_dist and
    initial pose; config: the controller's configuration, its v_max derived from the robot's table;
    params: the plant's table, default the model's) against the robot's limits (ratings.robot_limits),
    and refuse it when it is infeasible (`refusal`), unless `allow`: the verdict then goes with the run."""
    from wmr_codegen.ratings import robot_limits

    lim = robot_limits(config, sc.tau_max)
    verdict = assess_one(sc, model, {**model.params, **(params or {})}, slip_scale, lim.torque, sc.tau_dist, unmodeled,
                         lim.wheel_speed)
    if not verdict.feasible and not allow:
        raise refusal(verdict, sc, slip_scale, *sources, option=option)
    return verdict
