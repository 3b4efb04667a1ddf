"""`simulate --model DIR` and the sweep's `model` key: plant and controller of a regenerated robot."""
from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

import wmr_codegen
from wmr_codegen.cli import main
from wmr_codegen.params import load_params


@pytest.fixture(scope="module")
def robot(derived, tmp_path_factory):
    """What `generate --params my_robot.toml --out DIR` writes for the model (from the session's derivation)."""
    from derive.emit import casadi_module_source
    from wmr_codegen.generate import header_lines, inputs_hash

    params = {**load_params(), "m_c": 40.0, "r": 0.17, "b": 0.32}
    d = tmp_path_factory.mktemp("robot")
    text = casadi_module_source(derived, params, header_lines(params, inputs_hash(params), "CasADi functions of the WMR model"))
    (d / "model_functions.py").write_text(text)
    # Model.load checks every file the manifest lists; generate lists them all, this one lists the model.
    files = {"model_functions.py": hashlib.sha256(text.encode()).hexdigest()}
    (d / "manifest.json").write_text(json.dumps({"generator": "wmr-codegen", "params": params, "files": files}))
    return d, params


def test_simulate_model_dir_runs_that_robot(robot, tmp_path, capsys):
    d, params = robot
    assert wmr_codegen.Model.load(d).params == params
    # 1 s of transient does not track (exit 3); the figures are what this test compares
    assert main(["simulate", "--model", str(d), "--duration", "1", "--tau-max", "30", "--no-plots", "--out", str(tmp_path / "mine")]) == 3
    mine = json.loads((tmp_path / "mine" / "summary.json").read_text())
    twin = wmr_codegen.simulate("example1", model=d, duration=1.0, tau_max=30.0).summary
    packaged = wmr_codegen.simulate("example1", duration=1.0, tau_max=30.0).summary
    np.testing.assert_allclose(mine["rms_e"], twin["rms_e"], rtol=1e-12)
    assert not np.allclose(mine["rms_e"], packaged["rms_e"], rtol=1e-3)
    # the plant can differ from the controller's model: the packaged table on the plant only
    plant_only = wmr_codegen.simulate("example1", model=d, duration=1.0, tau_max=30.0, params=load_params()).summary
    assert not np.allclose(plant_only["rms_e"], twin["rms_e"], rtol=1e-3)


def test_a_sweep_with_a_model_key_runs_that_robot(robot, tmp_path):
    d, _ = robot
    spec = tmp_path / "mine.toml"
    spec.write_text(f"""
scenario = "example1"
model = "{d}"
duration = 1.0
runs = 2
[[controller]]
name = "proposed"
[vary]
slip_scale = [0.5, 1.5]
tau_max = 30.0
[success]
max_abs_e = 5.0
max_abs_tau = 30.0
""")
    df = wmr_codegen.sweep(spec, None, progress=False)
    for _, row in df.iterrows():
        alone = wmr_codegen.simulate("example1", model=d, duration=1.0, tau_max=30.0, slip_scale=row["slip_scale"]).summary
        np.testing.assert_allclose([row["rms_e_1"], row["rms_e_2"]], alone["rms_e"], rtol=1e-9)
