"""Run-time knobs: one compiled loop serves every value of the controller's numbers (controller/knobs.py)."""
from __future__ import annotations

import numpy as np
import pytest

from wmr_codegen.controller import knobs
from wmr_codegen.controller.config import load_config
from wmr_codegen.controller.core import build_controller
from wmr_codegen.controller.robot import for_robot
from wmr_codegen.model import Model
from wmr_codegen.sim.compiled import RunInputs, closed_loop
from wmr_codegen.sim.scenario import load_scenario

FIGURES = ("steady_state_max_abs_e", "steady_state_peak_abs_tau", "tau_variation", "rms_e", "peak_tau_commanded",
           "final_gamma_hat", "final_Gamma_hat", "final_W_hat_fro")


@pytest.fixture(scope="module")
def setup():
    m = Model.load()
    cfg = for_robot(load_config(), m)
    sc = load_scenario("example1").replace(duration=3.0, steady_state_from=1.5)
    loop = closed_loop(m, build_controller(m, cfg, tuple(knobs.KNOBS)), sc)
    return m, cfg, sc, loop


def _close(a: dict, b: dict) -> None:
    for k in FIGURES:
        np.testing.assert_allclose(np.asarray(a[k], float), np.asarray(b[k], float), rtol=1e-9, atol=1e-12, err_msg=k)


def test_the_knob_loop_gives_what_a_loop_with_the_values_compiled_in_gives(setup):
    """Other values of every kind of knob (gains, rates, layers, bounds, an initial value): the loop with
    the knobs as run-time inputs equals the loop built for that configuration, on every figure."""
    m, cfg, sc, loop = setup
    other = cfg.replace(Lambda=(6.0, 7.0), psi=0.3, slip_gain=90.0, K=(1.5, 1.2), P=0.7, kappa=0.2, gamma_hat_0=8.0,
                        sample_gain=0.025, layer_gain_max=5.0, damping=6.0, damping_max=8.0, torque_filter=120.0, Q=0.2,
                        W_max=6.0, gamma_hat_max=13.0, Gamma_hat_0=0.8, H=0.2)
    for c in (cfg, other):
        baked = closed_loop(m, build_controller(m, c), sc)
        run = RunInputs(tau_max=30.0, slip_scale=0.9)
        a = baked.run_metrics([run])[0]
        b = loop.run_metrics([RunInputs(tau_max=30.0, slip_scale=0.9, controller=c)])[0]
        _close(a, b)
    # and the values matter: the other configuration is another loop
    assert loop.run_metrics([RunInputs(tau_max=30.0, controller=other)])[0]["tau_variation"] != \
        loop.run_metrics([RunInputs(tau_max=30.0, controller=cfg)])[0]["tau_variation"]


def test_configurations_of_one_structure_share_one_loop_and_one_library(setup):
    m, cfg, sc, loop = setup
    again = closed_loop(m, build_controller(m, cfg.replace(damping=3.0, Lambda=(4.0, 4.0)), tuple(knobs.KNOBS)), sc)
    assert again is loop
    key = knobs.structure_key(cfg, tuple(knobs.KNOBS))
    assert key == knobs.structure_key(cfg.replace(damping=3.0, Q=1.0), tuple(knobs.KNOBS))
    assert key != knobs.structure_key(cfg.replace(hidden=10), tuple(knobs.KNOBS))


def test_a_run_of_another_structure_is_refused(setup):
    m, cfg, sc, loop = setup
    for bad in (cfg.replace(torque_filter=0.0), cfg.replace(law="linear"), cfg.replace(hidden=5)):
        with pytest.raises(ValueError, match="structure|differs"):
            loop.run_metrics([RunInputs(tau_max=30.0, controller=bad)])


def test_a_loop_without_knobs_keeps_its_step_and_takes_no_run_configuration():
    m = Model.load()
    cfg = for_robot(load_config(), m)
    ctl = build_controller(m, cfg)
    assert ctl.knobs == () and ctl.step.n_in() == 4 and ctl.step_export is not None
    assert build_controller(m, cfg, ("damping",)).step.n_in() == 5
    with pytest.raises(ValueError, match="not run-time knobs"):
        build_controller(m, cfg, ("alpha",))
