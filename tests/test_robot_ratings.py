"""The robot owns its limits: ratings in the table, a configuration in the robot's units, every executor.

docs/DECISIONS.md, "Any robot: the controller in the robot's own units".
"""
from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from wmr_codegen.controller.config import load_config, paper_config_path
from wmr_codegen.controller.robot import for_robot
from wmr_codegen.errors import InputError
from wmr_codegen.model import Model
from wmr_codegen.params import default_params_path

# The absolute values controller_smooth.toml held before it was normalized (S1-S7 argue each).
TABLE1_ABSOLUTE = {
    "v_max": 15.0, "kappa": 0.3, "input_scale": (10.0, 10.0, 10.0, 10.0, 20.0, 20.0), "K": (1.0, 1.0), "P": 1.0,
    "gamma_hat_0": 10.0, "layer_gain_max": 7.0, "damping_max": 10.0, "Q": 0.1, "W0_low": 0.0, "W0_high": 1.0,
    "gamma_hat_max": 14.0, "W_max": 5.0, "mu": 0.02,
}


def rated(model: Model, **ratings: float) -> Model:
    m = copy.copy(model)
    m.rated = dict(ratings)
    return m


@pytest.fixture(scope="module")
def table1() -> Model:
    return Model.load()


def test_the_packaged_table_is_rated_and_the_default_resolves_on_it_to_exactly_its_old_values(table1):
    assert table1.rated == {"top_speed": 20.0, "torque_limit": 30.0}
    cfg = for_robot(load_config(), table1)
    assert not cfg.is_relative
    for key, value in TABLE1_ABSOLUTE.items():
        assert getattr(cfg, key) == value, key  # bit for bit: the C of generated/ is unchanged
    assert dict(cfg.resolved_scales) == {"speed_scale": 20.0, "torque_scale": 30.0}


def test_speeds_scale_with_the_top_speed_and_torques_with_the_torque_limit(table1):
    base = for_robot(load_config(), table1)
    fast = for_robot(load_config(), rated(table1, top_speed=40.0, torque_limit=30.0))
    assert fast.v_max == 2 * base.v_max and fast.kappa == 2 * base.kappa
    assert fast.input_scale == tuple(2 * x for x in base.input_scale)
    assert fast.layer_gain_max == pytest.approx(base.layer_gain_max / 2) and fast.Q == pytest.approx(base.Q / 2)
    assert fast.K[0] == pytest.approx(base.K[0] / 2 ** base.alpha)
    assert fast.gamma_hat_0 == base.gamma_hat_0  # a torque: T is unchanged (min(30, 5 M1 40) = 30)
    strong = for_robot(load_config(), rated(table1, top_speed=20.0, torque_limit=15.0))
    assert strong.gamma_hat_0 == pytest.approx(base.gamma_hat_0 / 2) and strong.W_max == pytest.approx(base.W_max / 2)
    # A drive far stronger than the light mode needs: T = 5 M1 Omega, not the limit.
    M1 = float(np.linalg.eigvalsh(table1.M()).min())
    huge = for_robot(load_config(), rated(table1, top_speed=20.0, torque_limit=1000.0))
    assert dict(huge.resolved_scales)["torque_scale"] == pytest.approx(5 * M1 * 20.0)


def test_an_absolute_file_means_what_it_meant_on_any_robot(table1):
    paper = load_config(paper_config_path())
    assert not paper.is_relative
    assert for_robot(paper, rated(table1, top_speed=40.0, torque_limit=5.0)) == paper


def test_an_old_table_with_motor_top_speed_keeps_its_wheel_speed_bound(table1):
    old = copy.copy(table1)
    old.rated, old.unmodeled = {}, {"motor_top_speed": 16.7}
    assert for_robot(load_config(), old).v_max == pytest.approx(0.9 * 16.7)
    assert for_robot(load_config(paper_config_path()), old).v_max == pytest.approx(0.9 * 16.7)  # as before


def test_replacing_an_absolute_value_drops_the_normalized_key_it_replaces(table1):
    cfg = load_config().replace(v_max=20.0)
    assert "v_max_rel" not in dict(cfg.relative)
    assert for_robot(cfg, rated(table1, top_speed=40.0, torque_limit=30.0)).v_max == 20.0


def test_a_key_given_both_absolute_and_normalized_is_refused(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[dynamic]\nK = [1.0, 1.0]\nK_rel = [0.1, 0.1]\n")
    with pytest.raises(InputError, match="dynamic.K_rel.*not both"):
        load_config(f)
    f.write_text("[guard]\nv_max_rel = -0.5\n")
    with pytest.raises(InputError, match="guard.v_max_rel"):
        load_config(f)


def test_a_table_key_error_says_what_the_key_measures(tmp_path):
    from wmr_codegen.params import load_params

    text = default_params_path().read_text()
    f = tmp_path / "robot.toml"
    f.write_text("\n".join(line for line in text.splitlines() if not line.startswith("b = ")))
    with pytest.raises(InputError, match="'b'.*half the track"):
        load_params(f)
    f.write_text(text.replace("m_c = 30.0", "m_c = -1.0"))
    with pytest.raises(InputError, match="must be positive.*less its two driving wheels"):
        load_params(f)
    f.write_text(text.replace("torque_limit = 30.0", "torque_limit = 0.0"))
    with pytest.raises(InputError, match="'torque_limit'.*peak torque"):
        load_params(f)


def test_generate_records_the_ratings_and_the_c_header_states_them(tmp_path):
    from wmr_codegen.generate import render_all
    from wmr_codegen.params import load_params, load_ratings

    text = default_params_path().read_text().replace("top_speed = 20.0", "top_speed = 40.0")
    f = tmp_path / "robot.toml"
    f.write_text(text)
    rendered = render_all(load_params(f), load_config(), unmodeled={}, ratings=load_ratings(f))
    manifest = json.loads(rendered.files["manifest.json"])
    assert manifest["ratings"] == {"top_speed": 40.0, "torque_limit": 30.0}
    assert manifest["config"]["v_max"] == 30.0 and manifest["config_normalized"]["v_max_rel"] == 0.75
    header = rendered.files["c/wmr_controller.h"].decode()
    for line in ("#define WMR_TOP_SPEED 40.0", "#define WMR_TORQUE_LIMIT 30.0", "#define WMR_V_MAX 30.0"):
        assert line in header


def test_simulate_defaults_the_actuator_limit_to_the_rated_torque_limit(tmp_path):
    import wmr_codegen

    paper = paper_config_path()  # absolute gains, whose transient asks for far more than 2 N m
    model = rated(Model.load(), top_speed=20.0, torque_limit=2.0)
    # 2 N m cannot track Example 1 (refused as infeasible without the option): here only the clip is asked.
    clipped = wmr_codegen.simulate("example1", config=paper, model=model, duration=0.2, allow_infeasible=True)
    assert np.max(np.abs(clipped.result.tau_applied)) == pytest.approx(2.0)
    free = wmr_codegen.simulate("example1", config=paper, model=model, duration=0.2, tau_max=0.0)
    assert np.max(np.abs(free.result.tau_applied)) > 2.0


def test_the_slip_scale_reaches_the_c_controller_in_the_loop(table1):
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.sim.scenario import load_scenario
    from wmr_codegen.sim.sil import simulate_c

    sc = load_scenario("example1").replace(duration=0.5, steady_state_from=0.25)
    ctl = build_controller(table1, load_config())
    one = simulate_c(table1, ctl, sc, "c", slip_scale=1.0)
    none = simulate_c(table1, ctl, sc, "c", slip_scale=0.0)
    assert np.max(np.abs(one.x - none.x)) > 1e-3  # the slip moves the robot
    assert none.meta["max_abs_state_diff_vs_casadi"] < 1e-9  # compared with CasADi at the same slip scale
    assert math.isfinite(one.meta["max_abs_state_diff_vs_casadi"]) and one.meta["max_abs_state_diff_vs_casadi"] < 1e-9
