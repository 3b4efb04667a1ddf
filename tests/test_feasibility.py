"""Feasibility before a run (issue 15, item 3) against closed loops: feasible runs track, clearly
infeasible ones cannot (the smooth default, 30 N m limit unless stated)."""
from __future__ import annotations

import numpy as np
import pytest

from wmr_codegen import unmodeled as um

from wmr_codegen.controller.robot import robot_config
from wmr_codegen.controller.config import load_config
from wmr_codegen.controller.core import build_controller
from wmr_codegen.model import Model
from wmr_codegen.sim import feasibility as F
from wmr_codegen.sim.compiled import RunInputs, closed_loop
from wmr_codegen.sim.scenario import load_scenario

# (scenario, slip scale, tau_max, unmodeled, expected feasible)
POINTS = [
    ("example1", 0.5, 30.0, {}, True),
    ("example1", 1.8, 30.0, {}, False),  # the left wheel would need 18 rad/s or more, whatever the phase
    ("example2", 1.0, 30.0, {}, True),
    ("example2", 1.5, 30.0, {}, False),  # 17.3 rad/s against v_max = 15
    ("example2", 1.5, 30.0, {"motor_top_speed": 20.0 / um.V_MAX_MARGIN}, True),  # a faster motor: v_max 20
    ("example1", 0.5, 0.8, {"friction_coulomb_R": 1.0, "friction_coulomb_L": 1.0}, False),  # friction above the limit
]


def _assess(name, slip, tau_max, unmodeled):
    m = Model.load()
    sc = load_scenario(name)
    return F.assess(sc, m, [m.params], [slip], [sc.initial_pose[2]], [tau_max], [(0.0, 0.0)], [unmodeled],
                    robot_config(load_config(None), {}).v_max)[0]


@pytest.mark.parametrize("point", range(len(POINTS)))
def test_feasibility_agrees_with_the_closed_loop(point):
    name, slip, tau_max, unmodeled, expected = POINTS[point]
    verdict = _assess(name, slip, tau_max, unmodeled)
    assert verdict.feasible is expected, verdict.reason
    m = Model.load()
    cfg = robot_config(load_config(None), unmodeled)
    sc = load_scenario(name)
    loop = closed_loop(m, build_controller(m, cfg), sc, unmodeled=bool(unmodeled))
    fig = loop.run_metrics([RunInputs(slip_scale=slip, tau_max=tau_max, initial_pose=sc.initial_pose, tau_dist=(0.0, 0.0),
                                      unmodeled=unmodeled)], threads=1)[0]
    e = fig["steady_state_max_abs_e"]
    worst = np.inf if e[0] is None else max(e)
    if expected:
        # tracks: within the paper's e_1 bound in both components. (The default's e_2 of 13 mm holds
        # up to slip x1.25; at x1.5 it is 16 mm, docs/DECISIONS.md S7: the gains real sensors allow.)
        assert worst <= 0.025, (verdict, worst)
    else:
        assert worst > 0.05, (verdict, worst)  # no controller bounded like this one tracks


def test_the_speed_requirement_grows_with_the_slip_and_the_bound_follows_the_motor():
    speeds = [_assess("example2", s, 30.0, {}).wheel_speed for s in (0.0, 0.5, 1.0)]
    assert speeds[0] < speeds[1] < speeds[2]
    assert F.speed_bound({}, 15.0) == 15.0 and F.speed_bound({}, 0.0) == np.inf
    assert F.speed_bound({"motor_top_speed": 30.0}, 15.0) == pytest.approx(27.0)


def test_without_slip_the_wheels_need_what_the_no_slip_kinematics_say():
    """Example 1's line at 0.5 m/s with no slip: both wheels at v/r = 3.33 rad/s, once the heading settles."""
    m = Model.load()
    sc = load_scenario("example1")
    t = np.arange(0.0, 40.0, F.FEASIBILITY_STEP)
    v, vd = F.wheel_demand(sc, m.params, np.array([0.0]), np.array([0.0]), t)
    late = t >= 20.0
    np.testing.assert_allclose(v[:, 0, late], 0.5 / m.params["r"], rtol=1e-6)
    np.testing.assert_allclose(vd[:, 0, late], 0.0, atol=1e-6)
