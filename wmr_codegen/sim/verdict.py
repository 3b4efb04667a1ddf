"""Whether a run tracks, and if it does not, what happened: the one verdict of every executor.

`ok` means it tracks: the run reached its end, and the steady-state max|e| of each component
is within the tracking bound (the scenario's `tracking_bound`, or the option that replaces
it). A run whose integration finished is not `ok` for that. Otherwise the status says what
happened, the first of these that holds:

  estimator_diverged  the estimate went non-finite while the state was finite; or the run
                      stopped on a non-finite controller output (the state finite) after a
                      steady-state estimate error above estimator_bound; or it finished with
                      the steady-state RMS position error of the estimate above estimator_bound,
                      what the sensors justify
  stopped             the run did not reach its end (a non-finite plant state, a failing
                      integrator, a wall-time cap, a controller that refused its step): the run
                      itself failed; the message says what the estimate did before it
  no_steady_state     it finished with no sample in its steady-state window (steady_state_from
                      at or after the end: only the Python API can ask for it): nothing to judge
  infeasible          the run was judged infeasible before it ran (sim.feasibility) and was
                      run anyway (--allow-infeasible)
  ok                  within the tracking bound
  wheel_speed_bound   above the bound, and the wheel-speed bound held the controller's v_d
                      (v_max) in part of the steady state, at least as much of it as the torque limit
  torque_limit        above the bound, and the commanded torque was at the limit in part of
                      the steady state
  above_bound         above the bound, with neither limit active

The message gives the figures (the shares of the steady state, the error and the bound).
docs/DECISIONS.md, "A run that does not track says so", argues each threshold.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from wmr_codegen.ratings import Limits, robot_limits  # noqa: F401 (part of this module's API)
from wmr_codegen.sim.loop.accumulator import CAP_TOLERANCE  # v_d capped: the loop's own tolerance

if TYPE_CHECKING:
    from wmr_codegen.controller.config import ControllerConfig
    from wmr_codegen.sensors.suite import SensorSuite
    from wmr_codegen.sim.feasibility import Feasibility
    from wmr_codegen.sim.scenario import Scenario

STATUSES = ("ok", "estimator_diverged", "stopped", "no_steady_state", "infeasible", "wheel_speed_bound", "torque_limit",
            "above_bound")
# The estimate's steady-state RMS position error is "far above what the sensors justify" above
# ESTIMATOR_MARGIN times what an estimator that only holds the last fix errs by (the fix noise,
# plus the distance the target moves over the fix latency and one fix gap), and never below
# ESTIMATOR_FLOOR (the lab row's estimator goal): docs/DECISIONS.md gives the measurements.
ESTIMATOR_MARGIN = 3.0
ESTIMATOR_FLOOR = 1e-3  # m


@dataclass(frozen=True)
class Criteria:
    """What a run is judged against."""

    tracking_bound: tuple[float, float]  # m, steady-state max|e_1|, |e_2|
    limits: Limits
    estimator_bound: float | None = None  # m, steady-state RMS of the position estimate; None = no estimator
    feasibility: Feasibility | None = None  # the assessment before the run (None: not assessed)
    sensors: str = "ideal"  # the suite's name, for the message


def estimator_bound(suite: SensorSuite, target_speed: float) -> float | None:
    """The steady-state RMS position error of the estimate that the sensors justify, times
    ESTIMATOR_MARGIN: an estimator that held the last fix would err by the fix noise plus the
    distance covered over the latency and one gap between fixes (the period, stretched by the
    dropout); at least ESTIMATOR_FLOOR. None for the ideal suite (there is no estimator)."""
    if suite.ideal:
        return None
    gap = 1.0 / (suite.fix_rate * (1.0 - suite.fix_dropout))
    held = suite.fix_position_sigma + target_speed * (suite.fix_latency + gap)
    return max(ESTIMATOR_MARGIN * held, ESTIMATOR_FLOOR)


def criteria_for(scenario: Scenario, config: ControllerConfig, suite: SensorSuite | None = None,
                 feasibility: Feasibility | None = None, rate: float = 1000.0, target_speed: float | None = None) -> Criteria:
    """The criteria of one run: the scenario's tracking bound and tau_max (as the run sees them),
    the configuration's wheel-speed bound (robot_limits) and the suite's estimator bound, from the
    target's peak speed in the steady-state window (computed unless given)."""
    from wmr_codegen.sim.scenario import peak_target_speed

    bound = None
    if suite is not None and not suite.ideal:
        speed = peak_target_speed(scenario, rate) if target_speed is None else target_speed
        bound = estimator_bound(suite, speed)
    return Criteria(tuple(float(v) for v in scenario.tracking_bound), robot_limits(config, scenario.tau_max), bound,
                    feasibility, "ideal" if suite is None else suite.name)


def capped_fraction(vd: np.ndarray, ss: np.ndarray, v_max: float) -> float | None:
    """The share of steady-state samples whose v_d (2 x n) the wheel-speed bound v_max held
    (None without a bound or a steady state)."""
    if v_max <= 0 or not ss.any():
        return None
    peak = np.max(np.abs(vd[:, ss]), axis=0)
    return float(np.mean(peak >= v_max * (1 - CAP_TOLERANCE)))


def _pair(v: Sequence[float]) -> str:
    return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"


def _share(x: float) -> str:
    return f"{100 * x:.3g} %"


def judge(figures: dict, criteria: Criteria) -> dict:
    """status and message of a run (the module docstring) from its summary figures, with the
    criteria stated: tracking_bound, wheel_speed_bound, torque_limit, estimator_bound and, when
    assessed, the feasibility before the run."""
    bound, lim = criteria.tracking_bound, criteria.limits
    out: dict = {"tracking_bound": list(bound), "wheel_speed_bound": lim.wheel_speed, "torque_limit": lim.torque,
                 "estimator_bound": criteria.estimator_bound}
    feas = criteria.feasibility
    if feas is not None:
        out.update(feasible=bool(feas.feasible), feasible_wheel_speed=float(feas.wheel_speed),
                   feasible_torque_share=float(feas.torque_share))
    e = figures.get("steady_state_max_abs_e")
    error = "" if e is None else f"steady-state max|e| {_pair(e)} m"
    within = e is not None and all(np.isfinite(e)) and e[0] <= bound[0] and e[1] <= bound[1]
    versus = f"{error} {'within' if within else 'above'} the tracking bound {_pair(bound)} m" if error else ""

    def verdict(status: str, message: str) -> dict:
        return {**out, "status": status, "message": message}

    rms, est_bound = figures.get("estimator_rms_position_error"), criteria.estimator_bound
    estimate_off = est_bound is not None and rms is not None and not rms <= est_bound  # NaN is off too
    estimate = (f"the estimate's steady-state RMS position error {rms:.3g} m is above the {est_bound:.3g} m the "
                f"{criteria.sensors} sensors justify") if estimate_off else ""
    stopped = not figures.get("finished", False)
    first = figures.get("nonfinite", "")
    if first == "estimate" or (stopped and first == "controller output" and estimate_off):
        # The state was finite when the run stopped: the estimate went first (non-finite, or so far
        # off that the controller's output overflowed).
        return verdict("estimator_diverged", f"{estimate or 'the estimate went non-finite'}, and the run stopped: "
                       f"{figures.get('message')}")
    if stopped:
        # The plant (or the integrator) went first; what the estimate did before is said, not blamed.
        before = f"; before it, {estimate}" if estimate else ""
        return verdict("stopped", (figures.get("message") or "the run stopped") + before)
    if e is None:
        return verdict("no_steady_state", f"no sample at or after steady_state_from = {figures.get('steady_state_from')} s "
                       f"in a run of {figures.get('duration')} s: nothing to judge it by")
    if estimate_off:
        return verdict("estimator_diverged", f"{estimate}; {versus}")
    if feas is not None and not feas.feasible:
        return verdict("infeasible", f"judged infeasible before the run ({feas.reason}), run anyway; {versus}")
    if within:
        return verdict("ok", versus)
    capped = figures.get("steady_state_vd_capped_fraction") or 0.0
    saturated = figures.get("steady_state_saturated_fraction") or 0.0
    speed = f"the wheel-speed bound v_max = {lim.wheel_speed:.3g} rad/s held v_d in {_share(capped)} of the steady state"
    torque = f"the commanded torque was at the {lim.torque:.3g} N m limit in {_share(saturated)} of the steady state"
    if capped > 0 and capped >= saturated:
        return verdict("wheel_speed_bound", f"{speed}{f', and {torque}' if saturated > 0 else ''}; {versus}")
    if saturated > 0:
        return verdict("torque_limit", f"{torque}{f', and {speed}' if capped > 0 else ''}; {versus}")
    return verdict("above_bound", versus)
