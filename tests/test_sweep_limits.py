"""Issue 16: a sweep spec gets the limits of the other inputs, checked when it is loaded.

Each case ends in one line naming the spec file and the key, exit 2, and no sweep directory
(before the fix: a traceback, a run that "stops", or gigabytes, with manifest.json and chunks/
left behind)."""
from __future__ import annotations

from pathlib import Path

import pytest

from _badinput import cli, one_error_line
from test_seeds_outputs_and_duplicate_keys import fast_scenario

BASE = {
    "scenario": '"example1"', "runs": "4", "duration": "1.0",
    "body": '[[controller]]\nname = "p"\n[success]\nmax_abs_e = 1.0\nmax_abs_tau = 30.0\n',
}


def spec_file(tmp_path: Path, vary: str = "", **top: str) -> Path:
    values = {k: v for k, v in {**BASE, **top}.items() if k != "body" and v is not None}
    f = tmp_path / "spec.toml"
    f.write_text("".join(f"{k} = {v}\n" for k, v in values.items()) + BASE["body"] + vary)
    return f


def refused(tmp_path: Path, spec: Path, key: str, *extra: str) -> str:
    out = tmp_path / "sweep"
    code, _, err = cli("sweep", "--spec", str(spec), "--no-progress", *extra, "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and f"key '{key}'" in line, line
    assert not out.exists()
    return line


@pytest.mark.parametrize(
    "top, key, says",
    [
        ({"runs": "9223372036854775807"}, "runs", "limit of 1e+06"),
        ({"runs": "1000000000"}, "runs", "limit of 1e+06"),
        ({"runs": "1e9"}, "runs", "whole number"),
        ({"rate": "1e-9"}, "rate", "at least 1"),
        ({"rate": "1e12"}, "rate", "limit of 1e+07"),
        ({"duration": "1e9"}, "duration", "limit of 1e+07"),
        ({"duration": None, "rate": "1e-9"}, "rate", "at least 1"),  # the scenario's 40 s, a bad rate: the rate
        ({"duration": None, "rate": "1e12"}, "rate", "limit of 1e+07"),
    ],
)
def test_run_and_sample_counts_are_refused_at_spec_load(tmp_path, top, key, says):
    spec = spec_file(tmp_path, **top)
    line = refused(tmp_path, spec, key)
    assert str(spec) in line and says in line, line


def test_runs_from_the_command_line_get_the_same_limit(tmp_path):
    refused(tmp_path, spec_file(tmp_path), "--runs", "--runs", "9223372036854775807")


@pytest.mark.parametrize(
    "vary, key, says",
    [
        ("[vary.params]\nm_c = [0.0, 1.3]\n", "vary.params.m_c", "must be positive"),
        ("[vary.params]\nI_c = 0.0\n", "vary.params.I_c", "must be positive"),
        ("[vary.params]\nr = [-0.5, 1.0]\n", "vary.params.r", "must be positive"),
        ("[vary.params]\nb = [1e-14, 1.0]\n", "vary.params.b", "outside"),
        ("[vary.params]\nb = [1e-7, 1.0]\n", "vary.params.b", "condition number"),
        ("[vary.initial_pose]\nx = [0.0, 1e300]\n", "vary.initial_pose.x", "at most 1e+06"),
        ("[vary]\nslip_scale = { normal = [0.0, 1e6] }\n", "vary.slip_scale.normal", "above 1e+06"),
    ],
)
def test_factors_and_varied_inputs_out_of_range_are_refused_at_spec_load(tmp_path, vary, key, says):
    line = refused(tmp_path, spec_file(tmp_path, vary), key)
    assert says in line, line


def test_a_negative_factor_on_a_is_fine(tmp_path):
    from wmr_codegen.params import PARAMETER_KEYS
    from wmr_codegen.sim.sweep.spec import load_spec

    spec = load_spec(spec_file(tmp_path, "[vary.params]\na = [-1.0, 1.0]\n"), param_keys=PARAMETER_KEYS)
    assert spec.factors["a_factor"].a == -1.0


def test_memory_per_run_is_checked_against_the_budget(tmp_path, monkeypatch):
    from wmr_codegen.sim import limits

    monkeypatch.setattr(limits, "memory_budget", lambda: 1 << 30)
    (tmp_path / "big.toml").write_text("[rbf]\nhidden = 1000\n")
    spec = tmp_path / "spec.toml"
    spec.write_text('scenario = "example1"\nruns = 4\nduration = 3000.0\n[[controller]]\nname = "p"\nconfig = "big.toml"\n'
                    "[success]\nmax_abs_e = 1.0\nmax_abs_tau = 30.0\n")
    line = refused(tmp_path, spec, "duration")
    assert "GiB" in line


def test_a_target_beyond_the_wheel_speed_bound_is_refused_at_spec_load(tmp_path):
    sc = fast_scenario(tmp_path)
    line = refused(tmp_path, spec_file(tmp_path, scenario=f'"{sc}"'), "target")
    assert str(sc) in line and "141 m/s" in line


def test_the_packaged_specs_pass_their_own_checks():
    from wmr_codegen.params import PARAMETER_KEYS
    from wmr_codegen.sim.sweep.spec import PACKAGED, load_spec

    for name in PACKAGED:
        assert load_spec(name, param_keys=PARAMETER_KEYS).runs > 0


def test_memory_size_is_what_build_controller_gives():
    from wmr_codegen import Model
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.core import build_controller, memory_size

    for cfg in (load_config(), load_config().replace(law="world"), load_config().replace(hidden=3)):
        assert memory_size(cfg) == build_controller(Model.load(), cfg).n_mem
