"""A motor too slow for the scenario is blamed on the robot's motor_top_speed (the file and the key
where v_max comes from), not on the scenario's target: in simulate --params, a model directory,
a sweep's vary.unmodeled and the Python API. Without the key, the target is still named."""
from __future__ import annotations

import json
import shutil

import pytest

from _badinput import TABLE1, cli, one_error_line
from test_sweep_limits import refused, spec_file

# Example 1's target moves at 0.5 m/s; 2 rad/s gives v_max = 1.8 rad/s and P at most 0.45 m/s.
SLOW = 2.0


def test_simulate_params_names_the_robot_file_and_motor_top_speed(tmp_path):
    f = tmp_path / "slow.toml"
    f.write_text(TABLE1 + f"motor_top_speed = {SLOW}\n")
    out = tmp_path / "run"
    code, _, err = cli("simulate", "--params", str(f), "--duration", "1", "--no-plots", "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and line.startswith(f"wmr-codegen: error: {f}: key 'motor_top_speed': "), line
    assert "'target'" not in line and "2.222 rad/s" in line and not out.exists(), line


def test_a_model_directory_names_its_manifest_and_key(tmp_path):
    from wmr_codegen.model import packaged_generated_dir

    d = tmp_path / "model"
    shutil.copytree(packaged_generated_dir(), d, ignore=shutil.ignore_patterns("__pycache__"))
    manifest = json.loads((d / "manifest.json").read_text())
    manifest["unmodeled"] = {"motor_top_speed": SLOW}
    (d / "manifest.json").write_text(json.dumps(manifest))
    code, _, err = cli("simulate", "--model", str(d), "--duration", "1", "--no-plots", "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and f"{d / 'manifest.json'}: key 'unmodeled.motor_top_speed': too slow" in line, line


def test_a_sweep_names_vary_unmodeled_motor_top_speed(tmp_path):
    line = refused(tmp_path, spec_file(tmp_path, f"[vary.unmodeled]\nmotor_top_speed = {SLOW}\n"), "vary.unmodeled.motor_top_speed")
    assert "too slow for example1" in line, line


def test_the_api_names_the_params_keyword():
    import tomllib

    import wmr_codegen
    from wmr_codegen.errors import InputError

    params = {**tomllib.loads(TABLE1), "motor_top_speed": SLOW}
    with pytest.raises(InputError, match=r"wmr_codegen.simulate\(params=...\): key 'motor_top_speed': too slow"):
        wmr_codegen.simulate("example1", params=params, duration=1.0)


def test_a_fast_target_without_a_motor_key_still_names_the_target(tmp_path):
    from test_seeds_outputs_and_duplicate_keys import fast_scenario

    sc = fast_scenario(tmp_path)
    code, _, err = cli("simulate", "--scenario", str(sc), "--no-plots", "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and f"{sc}: key 'target'" in line, line
