"""controller_field.toml on field sensors (issue 14): the nearest of the field row's bounds within
reach are met, torque variation <= 0.1 N m a sample and no sample at the limit, and the default's
lab gains do not meet them there (docs/DECISIONS.md, S7)."""
from __future__ import annotations

import pytest

import wmr_codegen
from wmr_codegen.controller.config import data_path


@pytest.mark.slow
@pytest.mark.parametrize("example", ["example1", "example2"])
def test_the_field_gains_meet_the_field_rows_variation_and_limit_bounds(example):
    field = wmr_codegen.simulate(example, config=data_path("controller_field.toml"), sensors="field", tau_max=30.0, seed=1).summary
    # it runs to its end; it does not track to the examples' bound (no heading fix: DECISIONS S7), and says so
    assert field["finished"] and field["status"] != "ok"
    assert max(field["tau_variation"]) <= 0.1 and field["steady_state_saturated_fraction"] == 0.0
    assert field["clipped_fraction"] == 0.0
    lab_gains = wmr_codegen.simulate(example, sensors="field", tau_max=30.0, seed=1).summary
    assert max(lab_gains["tau_variation"]) > 0.2  # the lab gains turn the field's noise into 0.28


@pytest.mark.slow
def test_the_default_keeps_the_lab_row_at_2_khz():
    """The layers' chord-gain cap rho M1/dt doubles at 2 kHz; layer_gain_max holds it at 7 N m s/rad,
    which is what the sensors' noise asks (S7). Without it: 17 N m peaks and 0.13 N m a sample."""
    s = wmr_codegen.simulate("example1", sensors="lab", tau_max=30.0, seed=1, rate=2000.0).summary
    e = s["steady_state_max_abs_e"]
    assert e[0] <= 0.025 and e[1] <= 0.013
    assert max(s["steady_state_peak_abs_tau"]) <= 5.0 and max(s["tau_variation"]) <= 0.05
