"""The robot table's optional plant keys (issue 15, items 1-2): checks, and v_max from the motor."""
from __future__ import annotations

import json

import pytest

from wmr_codegen import unmodeled as um

from wmr_codegen.controller.robot import robot_config
from wmr_codegen.cli import main
from wmr_codegen.controller.config import load_config
from wmr_codegen.errors import InputError
from wmr_codegen.params import default_params_path, load_params, load_unmodeled


def _table(tmp_path, extra: str):
    f = tmp_path / "robot.toml"
    f.write_text(default_params_path().read_text() + extra)
    return f


def test_the_packaged_table_has_none_and_a_table_with_them_reads_them(tmp_path):
    assert load_unmodeled() == {}
    f = _table(tmp_path, "friction_coulomb_R = 0.4   # N m\npayload_dy = -0.05   # m\nmotor_top_speed = 20.0   # rad/s\n")
    assert load_unmodeled(f) == {"friction_coulomb_R": 0.4, "payload_dy": -0.05, "motor_top_speed": 20.0}
    assert load_params(f) == load_params()  # they never enter the derivation


BAD = [
    ("friction_coulomb_L = -0.1", "friction_coulomb_L", "must not be negative"),
    ("payload_mass = \"heavy\"", "payload_mass", "not a number"),
    ("motor_lag = 30.0", "motor_lag", "must be at most 10"),
    ("motor_top_speed = 0.0", "motor_top_speed", "must be positive"),
    ("motor_torque_rate = nan", "motor_torque_rate", "not finite"),
    ("payload_dx = 1e9", "payload_dx", "must be at most 1000"),
]


@pytest.mark.parametrize("line,key,reason", BAD)
def test_a_bad_optional_key_is_one_line_naming_file_key_and_reason_exit_2(line, key, reason, tmp_path, capsys):
    f = _table(tmp_path, line + "\n")
    code = main(["simulate", "--params", str(f), "--duration", "0.01", "--no-plots", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert str(f) in err and f"'{key}'" in err and reason in err, err
    assert not (tmp_path / "o").exists()
    with pytest.raises(InputError):
        load_unmodeled(f)


def test_v_max_derives_from_the_motor_top_speed_and_is_unchanged_without_it():
    cfg = load_config(None)
    assert robot_config(cfg, {}).v_max == 15.0  # the normalized default on Table 1 (DECISIONS 16)
    assert robot_config(cfg, {"friction_coulomb_R": 1.0}).v_max == 15.0
    assert robot_config(cfg, {"motor_top_speed": 20.0}).v_max == pytest.approx(um.V_MAX_MARGIN * 20.0)


def test_simulate_with_a_motor_in_the_plant_table_derives_v_max_and_runs_the_variant(tmp_path):
    from wmr_codegen.sim.single import run_single

    f = _table(tmp_path, "motor_top_speed = 20.0\nmotor_lag = 0.004\n")
    one = run_single("example1", params=f, duration=0.5, tau_max=30.0)
    assert one.config.v_max == pytest.approx(18.0)
    assert one.result.status == "finished"


def test_generate_records_the_optional_keys_and_a_model_directory_brings_them_back(tmp_path):
    from wmr_codegen.model import Model

    f = _table(tmp_path, "motor_top_speed = 25.0\nfriction_viscous_L = 0.02\n")
    out = tmp_path / "robot"
    assert main(["generate", "--params", str(f), "--out", str(out), "--quiet"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["unmodeled"] == {"friction_viscous_L": 0.02, "motor_top_speed": 25.0}
    assert manifest["config"]["v_max"] == pytest.approx(22.5)  # the C controller's bound
    assert Model.load(out).unmodeled == manifest["unmodeled"]
    assert Model.load().unmodeled == {}  # the packaged Table 1 has none, and its manifest no such key
