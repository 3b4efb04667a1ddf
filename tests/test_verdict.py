"""A run that does not track says so: the verdict of sim/verdict.py, its statuses, their order, and the
figures they rest on (the share of the steady state whose v_d the wheel-speed bound held, the estimator's
bound), the same in the loop's own figures as in the summary of the full series."""
from __future__ import annotations

import math

import numpy as np
import pytest

import wmr_codegen
from wmr_codegen.controller.config import load_config
from wmr_codegen.sensors.suite import load_suite
from wmr_codegen.sim import verdict as V
from wmr_codegen.sim.feasibility import Feasibility
from wmr_codegen.sim.results import summarize

BOUND = (0.025, 0.013)
LIMITS = V.Limits(15.0, 30.0)


def _figures(**changes) -> dict:
    """The figures a judged run has, for a run that finished within the bound (then changed)."""
    base = {"finished": True, "nonfinite": "", "message": "", "steady_state_max_abs_e": [0.01, 0.005],
            "steady_state_vd_capped_fraction": 0.0, "steady_state_saturated_fraction": 0.0,
            "estimator_rms_position_error": None, "steady_state_from": 5.0, "duration": 10.0}
    return {**base, **changes}


def _judge(figures: dict, estimator_bound=None, feasibility=None) -> dict:
    return V.judge(figures, V.Criteria(BOUND, LIMITS, estimator_bound, feasibility, "lab"))


FEASIBLE, INFEASIBLE = Feasibility(True, 10.0, 15.0, 0.1), Feasibility(False, 18.0, 15.0, 0.1)
ABOVE = [0.03, 0.005]  # e_1 above its bound, e_2 within


@pytest.mark.parametrize("figures,estimator_bound,feasibility,status", [
    (_figures(), None, FEASIBLE, "ok"),
    (_figures(steady_state_max_abs_e=[0.025, 0.013]), None, None, "ok"),  # the bound itself is within
    (_figures(steady_state_max_abs_e=ABOVE), None, None, "above_bound"),
    (_figures(steady_state_max_abs_e=[0.01, 0.0131]), None, None, "above_bound"),  # each component its own bound
    (_figures(steady_state_max_abs_e=[math.nan, 0.0]), None, None, "above_bound"),
    (_figures(steady_state_max_abs_e=ABOVE, steady_state_vd_capped_fraction=0.3), None, None, "wheel_speed_bound"),
    (_figures(steady_state_max_abs_e=ABOVE, steady_state_saturated_fraction=0.2), None, None, "torque_limit"),
    # both limits active: the one that held more of the steady state (the wheel speed on a tie)
    (_figures(steady_state_max_abs_e=ABOVE, steady_state_vd_capped_fraction=0.1, steady_state_saturated_fraction=0.2),
     None, None, "torque_limit"),
    (_figures(steady_state_max_abs_e=ABOVE, steady_state_vd_capped_fraction=1.0, steady_state_saturated_fraction=1.0),
     None, None, "wheel_speed_bound"),
    # within the bound, a limit that was active is no reason not to be ok
    (_figures(steady_state_vd_capped_fraction=0.5, steady_state_saturated_fraction=0.5), None, None, "ok"),
    # the estimate: off by more than the sensors justify is not ok, within the tracking bound or not
    (_figures(estimator_rms_position_error=8587.0), 0.018, None, "estimator_diverged"),
    (_figures(estimator_rms_position_error=0.02), 0.018, None, "estimator_diverged"),
    (_figures(estimator_rms_position_error=math.inf), 0.018, None, "estimator_diverged"),
    (_figures(estimator_rms_position_error=math.nan), 0.018, None, "estimator_diverged"),
    (_figures(estimator_rms_position_error=3.3e-4), 0.018, None, "ok"),
    (_figures(finished=False, nonfinite="estimate", message="non-finite estimate at t = 1.0000 s",
              steady_state_max_abs_e=None), 0.018, None, "estimator_diverged"),
    (_figures(finished=False, nonfinite="controller output", message="non-finite controller output at t = 12.2 s",
              estimator_rms_position_error=math.inf), 0.018, None, "estimator_diverged"),
    # the plant went first: stopped, whatever the estimate did (the message says what it did)
    (_figures(finished=False, nonfinite="state", message="non-finite state at t = 0.0040 s",
              estimator_rms_position_error=math.inf), 0.018, None, "stopped"),
    (_figures(finished=False, nonfinite="controller output", message="non-finite controller output at t = 2.9 s",
              estimator_rms_position_error=None), 0.018, None, "stopped"),
    (_figures(finished=False, message="cvodes failed in [0.50, 1.00] s: ..."), None, None, "stopped"),
    (_figures(steady_state_max_abs_e=None), None, None, "no_steady_state"),
    # judged infeasible before it ran and run anyway: not ok, even within the bound
    (_figures(), None, INFEASIBLE, "infeasible"),
    (_figures(steady_state_max_abs_e=ABOVE, steady_state_vd_capped_fraction=0.9), None, INFEASIBLE, "infeasible"),
])
def test_each_status_is_the_first_that_holds(figures, estimator_bound, feasibility, status):
    got = _judge(figures, estimator_bound, feasibility)
    assert got["status"] == status, got
    assert got["status"] in V.STATUSES and got["message"] and "\n" not in got["message"]
    assert got["tracking_bound"] == list(BOUND) and got["wheel_speed_bound"] == 15.0 and got["torque_limit"] == 30.0
    assert got["estimator_bound"] == estimator_bound
    if feasibility is not None:
        assert got["feasible"] is feasibility.feasible


def test_the_message_gives_the_shares_the_error_and_the_bound():
    got = _judge(_figures(steady_state_max_abs_e=[1.6, 2.29], steady_state_vd_capped_fraction=0.444,
                          steady_state_saturated_fraction=0.1))
    assert got["status"] == "wheel_speed_bound"
    assert "v_max = 15 rad/s held v_d in 44.4 % of the steady state" in got["message"]
    assert "at the 30 N m limit in 10 % of the steady state" in got["message"]
    assert "max|e| [1.6, 2.29] m above the tracking bound [0.025, 0.013] m" in got["message"]
    got = _judge(_figures(estimator_rms_position_error=8587.0), 0.0381)
    assert "8.59e+03 m is above the 0.0381 m the lab sensors justify" in got["message"]


def test_the_estimator_bound_is_what_holding_the_last_fix_would_err_by_times_the_margin():
    """3 x (sigma + speed x (latency + the gap between fixes)): lab at Example 1's 0.5 m/s is
    3 x (0.2 mm + 0.5 x (7 + 5) mm) = 18.6 mm; field 3 x (1 cm + 0.5 x (50 + 51) ms) = 0.18 m;
    perfect fixes on a target at rest get the floor; the ideal suite has no estimator."""
    lab, field = load_suite("lab"), load_suite("field")
    assert V.estimator_bound(lab, 0.5) == pytest.approx(3 * (2e-4 + 0.5 * (0.007 + 0.005)))
    assert V.estimator_bound(field, 0.5) == pytest.approx(3 * (0.01 + 0.5 * (0.05 + 1 / (20 * 0.98))))
    import dataclasses

    perfect = dataclasses.replace(lab, fix_position_sigma=0.0, fix_latency=0.0)
    assert V.estimator_bound(perfect, 0.0) == V.ESTIMATOR_FLOOR
    assert V.estimator_bound(load_suite("ideal"), 0.5) is None


def test_v_d_counts_as_capped_only_at_the_bound():
    vd = np.array([[15.0, 14.9, -15.0 * (1 - 1e-7), 3.0], [2.0, -3.0, 1.0, -15.0]])
    ss = np.array([True, True, True, False])
    assert V.capped_fraction(vd, ss, 15.0) == pytest.approx(2 / 3)  # the fourth is outside the steady state
    assert V.capped_fraction(vd, ss, 0.0) is None  # no bound, nothing to cap


def test_in_loop_figures_equal_summarize_for_the_new_figures_and_the_verdict():
    """Example 1 over 4 s: the robot is still catching up at the wheel-speed bound in part of the
    steady state (t >= 2 s), so the share is strictly between 0 and 1, in the loop as in the series."""
    run = wmr_codegen.simulate("example1", tau_max=30.0, duration=4.0)
    fig = run.loop.run_metrics([run.inputs], criteria=[run.loop.criteria(run.inputs)])[0]
    full = summarize(run.result, run.scenario, run.loop.criteria(run.inputs))
    assert 0 < fig["steady_state_vd_capped_fraction"] < 1
    for key in ("status", "message", "finished", "nonfinite", "steady_state_vd_capped_fraction", "tracking_bound"):
        assert fig[key] == full[key], (key, fig[key], full[key])
    assert fig["status"] == "wheel_speed_bound"


def test_a_run_stopped_by_the_plant_says_state_in_the_loop_and_in_the_series():
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.model import Model
    from wmr_codegen.sim.compiled import RunInputs, run_one
    from wmr_codegen.sim.scenario import load_scenario

    m = Model.load()
    sc = load_scenario("example1").replace(duration=0.5, steady_state_from=0.25)
    run = run_one(m, build_controller(m, load_config()), sc, RunInputs(params={"b": 1e-4}, slip_scale=2.0, tau_max=30.0))
    fig = run.loop.run_metrics([run.inputs])[0]
    assert run.summary["status"] == fig["status"] == "stopped" and run.summary["nonfinite"] == fig["nonfinite"] == "state"
    assert run.result.status == "stopped" and "non-finite state" in run.summary["message"]


def test_a_controller_that_refuses_its_step_stops_the_run_and_it_says_so(tmp_path):
    """The SIL/PIL port: a step refused with WMR_ERR_INPUT (a non-finite measurement, which with the
    meas cut is the estimate) ends the run there, with what it recorded, instead of an exception."""
    from wmr_codegen.cbuild import load_controller
    from wmr_codegen.controller.core import N_DIAG, build_controller
    from wmr_codegen.model import Model
    from wmr_codegen.sim.loop.port import StepRefused
    from wmr_codegen.sim.runner import simulate_sil
    from wmr_codegen.sim.scenario import load_scenario
    from wmr_codegen.sim.sil import export_c
    from wmr_codegen.sim.verdict import criteria_for

    m, cfg = Model.load(), load_config()
    ctl = build_controller(m, cfg)
    c_dir = export_c(ctl, m, tmp_path)
    lib = load_controller(c_dir, "double", ctl.n_mem, N_DIAG)

    class RefusesAt:
        """The C controller, refusing from sample 300 on as a firmware does on a non-finite input."""

        def __init__(self):
            self.k = 0

        def mem(self):
            return lib.mem()

        def step(self, meas, ref, dt):
            self.k += 1
            if self.k > 300:
                raise StepRefused(1, "the test's controller")
            return lib.step(meas, ref, dt)

    lab = load_suite("lab")
    sc = load_scenario("example1").replace(duration=1.0, steady_state_from=0.1)
    res = simulate_sil(m, ctl, sc, c_dir, "double", stepper=RefusesAt(), sensors=lab)
    assert res.status == "stopped" and res.t.size == 300 and res.nonfinite == "estimate"
    assert "WMR_ERR_INPUT" in res.message and "t = 0.3000 s" in res.message
    s = summarize(res, sc, criteria_for(sc, cfg, lab))
    assert s["status"] == "estimator_diverged" and not s["finished"]
