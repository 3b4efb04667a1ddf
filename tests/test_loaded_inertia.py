"""The conditioning check of M of (5) is on the matrix the plant integrates, M + dM with the
robot's payload: in `generate --params`, `simulate --params`, the Python API, model loading and
sweeps (vary.params x vary.unmodeled). Table 1 with a thin axle (b = 1e-4) has a usable M
(condition number 4.9e7); a 1e6 kg payload 1 km off G makes M + dM singular in double (off to
the left) or of condition number 1e14 (ahead), and the run 'tracked' to 3.5e6 m."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from _badinput import TABLE1, cli, one_error_line
from test_sweep_limits import refused, spec_file

THIN = TABLE1.replace("b = 0.3 ", "b = 1e-4 ")
CASES = {"left": ("payload_dy", "not positive definite"), "ahead": ("payload_dx", "condition number 9.99e+13")}


def robot(tmp_path: Path, offset: str, **extra: float) -> Path:
    assert THIN != TABLE1
    key = CASES[offset][0]
    f = tmp_path / f"thin-{offset}.toml"
    f.write_text(THIN + "payload_mass = 1e6\n" + f"{key} = 1e3\n" + "".join(f"{k} = {v}\n" for k, v in extra.items()))
    return f


@pytest.mark.parametrize("offset", CASES)
def test_simulate_params_refuses_an_unusable_loaded_M(tmp_path, offset):
    key, says = CASES[offset]
    f, out = robot(tmp_path, offset), tmp_path / "run"
    code, _, err = cli("simulate", "--params", str(f), "--tau-max", "30", "--duration", "0.5", "--no-plots", "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and str(f) in line and f"key '{key}'" in line and says in line, line
    assert "with the payload" in line and not out.exists()


def test_the_thin_robot_without_the_payload_is_accepted(tmp_path):
    """The check blames the payload, not the robot: the same table without it loads."""
    from wmr_codegen import Model
    from wmr_codegen.sim.plant import plant_params

    f = tmp_path / "thin.toml"
    f.write_text(THIN)
    assert plant_params(f, Model.load())["b"] == 1e-4


def test_the_api_refuses_an_unusable_loaded_M():
    import wmr_codegen
    from wmr_codegen.errors import InputError
    from wmr_codegen.params import validate_params

    params = {**validate_params(__import__("tomllib").loads(THIN), "thin"), "payload_mass": 1e6, "payload_dy": 1e3}
    with pytest.raises(InputError, match="key 'payload_dy'.*with the payload"):
        wmr_codegen.simulate("example1", params=params, duration=0.1)


@pytest.mark.parametrize("offset", CASES)
def test_generate_params_refuses_an_unusable_loaded_M(tmp_path, monkeypatch, derived, offset):
    """generate checks M + dM from the derivation itself (the session's derivation stands in for a new one)."""
    import derive.model

    monkeypatch.setattr(derive.model, "derive_model", lambda: derived)
    key, says = CASES[offset]
    f, out = robot(tmp_path, offset), tmp_path / "model"
    code, _, err = cli("generate", "--quiet", "--params", str(f), "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and str(f) in line and f"key '{key}'" in line and says in line, line
    assert not out.exists()


def test_generate_and_the_plant_agree_on_dM(derived):
    """The derivation's dM (generate's check) and the emitted payload_M (the plant's) are one matrix."""
    from wmr_codegen import Model
    from wmr_codegen.generate import payload_inertia_function
    from wmr_codegen.params import load_params
    from wmr_codegen.sim.plant import parametric_inertia

    params, pay = load_params(), [12.0, 0.3, 0.07, -0.05]
    _, share = parametric_inertia(Model.load())
    np.testing.assert_allclose(payload_inertia_function(derived)(params, pay), share(params, pay), rtol=1e-12, atol=0)


def test_model_loading_refuses_a_recorded_payload_that_makes_M_unusable(tmp_path, monkeypatch, derived):
    """A model directory whose manifest records such a payload (written before this check, or edited:
    the manifest is not hashed) is refused when it is loaded, naming the manifest and the key."""
    import tomllib

    import derive.model
    from wmr_codegen import Model
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.errors import InputError
    from wmr_codegen.generate import render_all, write_rendered
    from wmr_codegen.params import validate_params

    monkeypatch.setattr(derive.model, "derive_model", lambda: derived)
    d = tmp_path / "thin"
    write_rendered(render_all(validate_params(tomllib.loads(THIN), "thin"), load_config()), d)
    manifest = json.loads((d / "manifest.json").read_text())
    manifest["unmodeled"] = {"payload_mass": 1e6, "payload_dx": 1e3}
    (d / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match=r"manifest.json: key 'unmodeled.payload_dx'.*with the payload.*9.99e\+13"):
        Model.load(d)
    manifest["unmodeled"] = {"payload_mass": 20.0, "payload_dx": 0.1}  # a payload it can carry loads
    (d / "manifest.json").write_text(json.dumps(manifest))
    assert Model.load(d).unmodeled["payload_dx"] == 0.1


THIN_FACTOR = "[vary.params]\nb = 3.3333333e-4\n"  # b = 1e-4


@pytest.mark.parametrize("vary, key", [
    (THIN_FACTOR + "[vary.unmodeled]\npayload_mass = 1e6\npayload_dy = [0.0, 1e3]\n", "vary.unmodeled.payload_dy"),
    (THIN_FACTOR + "[vary.unmodeled]\npayload_mass = [0.0, 1e6]\npayload_dx = 1e3\n", "vary.unmodeled.payload_dx"),
    ("[vary.params]\nb = [3.3333333e-4, 1.0]\n[vary.unmodeled]\npayload_mass = 1e6\npayload_dx = 1e3\n", "vary.unmodeled.payload_dx"),
])
def test_a_sweep_whose_ranges_reach_an_unusable_loaded_M_is_refused_at_spec_load(tmp_path, vary, key):
    line = refused(tmp_path, spec_file(tmp_path, vary), key)
    assert "with the payload" in line, line


def test_every_design_point_of_a_sweep_is_checked_not_only_the_corners(tmp_path):
    """check_design_rows: a drawn robot whose M + dM is unusable is refused by its design point and key,
    even where the corners of the ranges pass (here: a row put inside a box whose corners are fine)."""
    from wmr_codegen import Model
    from wmr_codegen.errors import InputError
    from wmr_codegen.params import PARAMETER_KEYS
    from wmr_codegen.sim.sweep.checks import check_design_rows
    from wmr_codegen.sim.sweep.spec import design, load_spec

    spec = load_spec(spec_file(tmp_path, THIN_FACTOR + "[vary.unmodeled]\npayload_mass = [0.0, 1e6]\npayload_dy = [0.0, 1.0]\n"),
                     param_keys=PARAMETER_KEYS)
    rows, model = design(spec), Model.load()
    check_design_rows(spec, model, rows)  # the drawn robots are usable
    rows["payload_mass"][1], rows["payload_dy"][1] = 1e6, 1e3
    with pytest.raises(InputError, match=r"key 'vary.unmodeled.payload_dy'.*design point 1 \(b = 0.0001, payload_mass = 1e\+06, "
                                         r"payload_dy = 1000\): M of \(5\) with the payload"):
        check_design_rows(spec, model, rows)


def test_a_sweep_run_checks_its_design_points_before_writing(tmp_path, monkeypatch):
    """execute() calls the row check before anything is written (a design point made bad by hand)."""
    import wmr_codegen.sim.sweep.run as run
    from wmr_codegen.errors import InputError
    from wmr_codegen.params import PARAMETER_KEYS
    from wmr_codegen.sim.sweep.spec import design, load_spec

    spec = load_spec(spec_file(tmp_path, THIN_FACTOR + "[vary.unmodeled]\npayload_mass = [0.0, 20.0]\npayload_dy = [0.0, 0.1]\n"),
                     param_keys=PARAMETER_KEYS)

    def bad_design(s):
        rows = design(s)
        rows["payload_mass"][0], rows["payload_dy"][0] = 1e6, 1e3
        return rows

    monkeypatch.setattr(run, "design", bad_design)
    out = tmp_path / "sweep"
    with pytest.raises(InputError, match="design point 0"):
        run.execute(spec, out, progress=False)
    assert not out.exists()


def test_the_packaged_unmodeled_spec_still_loads():
    from wmr_codegen.params import PARAMETER_KEYS
    from wmr_codegen.sim.sweep.spec import load_spec

    assert load_spec("unmodeled", param_keys=PARAMETER_KEYS).runs == 384
