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
    assert field["status"] == "ok"
    assert max(field["tau_variation"]) <= 0.1 and field["steady_state_saturated_fraction"] == 0.0
    assert field["clipped_fraction"] == 0.0
    lab_gains = wmr_codegen.simulate(example, sensors="field", tau_max=30.0, seed=1).summary
    assert max(lab_gains["tau_variation"]) > 0.2  # the lab gains turn the field's noise into 0.28
