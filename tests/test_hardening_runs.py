"""Issue 10, bad input to a run: sample counts, memory, network size, --tau-max, an integrator stall.
Each ends in one line and exit 2 (or a stopped run with a one-line reason), nothing written."""
from __future__ import annotations

from pathlib import Path

import pytest

from _badinput import MAX_HIDDEN, cli, one_error_line
from wmr_codegen.controller.config import load_config
from wmr_codegen.errors import InputError


# 1. Sample count ----------------------------------------------------------------

@pytest.mark.parametrize(
    "args, key",
    [
        (["--rate", "inf"], "--rate"),
        (["--rate", "nan"], "--rate"),
        (["--duration", "inf"], "--duration"),
        (["--duration", "1e308"], "--duration"),
        (["--duration", "1e-4"], "--duration"),
        (["--rate", "1", "--duration", "0.5"], "--duration"),
        (["--rate", "1e-9"], "--rate"),
        (["--rate", "1e-9", "--controller-impl", "c"], "--rate"),
        (["--duration", "1e9"], "--duration"),
        (["--rate", "1e9"], "--rate"),
        (["--duration", "-1"], "--duration"),
        (["--mode", "continuous", "--duration", "1e9"], "--duration"),
    ],
)
def test_1_sample_count_is_refused_up_front_naming_the_option(tmp_path, args, key):
    out = tmp_path / "run"
    code, _, err = cli("simulate", *args, "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and f"key '{key}'" in line and "command line" in line, line
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_1_scenario_duration_1e308_names_the_scenario_file_and_key(tmp_path):
    sc = tmp_path / "long.toml"
    sc.write_text(
        (Path(__file__).resolve().parents[1] / "wmr_codegen/data/scenarios/example1.toml").read_text()
        .replace("duration = 40.0", "duration = 1e308")
    )
    assert "1e308" in sc.read_text()
    code, _, err = cli("simulate", "--scenario", str(sc), "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and str(sc) in line and "key 'duration'" in line and "limit" in line


def test_1_memory_estimate_against_the_budget(tmp_path, monkeypatch):
    """hidden = 1000 for 1000 s at 1 kHz is about 50 GB: refused against a 1 GiB budget."""
    from wmr_codegen.sim import limits

    cfg = tmp_path / "big.toml"
    cfg.write_text(f"[rbf]\nhidden = {MAX_HIDDEN}\n")
    monkeypatch.setattr(limits, "memory_budget", lambda: 1 << 30)
    code, _, err = cli("simulate", "--config", str(cfg), "--duration", "1000", "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and "key '--duration'" in line and "GiB" in line
    with pytest.raises(InputError, match="GiB"):
        limits.check_memory(10**6, 1001, 2007, 9, limits.Source("f", "duration"), budget=1 << 30)
    assert limits.check_memory(40_000, 21, 47, 9, limits.Source("f", "duration"), budget=1 << 30) < 1 << 30


# 2. Network size ------------------------------------------------------------------

@pytest.mark.parametrize("hidden", ["1000000000", "100000", str(MAX_HIDDEN + 1), "0", "-3", "2.5", "true", '"20"'])
def test_2_rbf_hidden_is_bounded_and_the_bound_is_in_the_error(tmp_path, hidden):
    from wmr_codegen.controller import config

    assert config.MAX_HIDDEN == MAX_HIDDEN
    cfg = tmp_path / "net.toml"
    cfg.write_text(f"[rbf]\nhidden = {hidden}\n")
    code, _, err = cli("generate", "--config", str(cfg), "--out", str(tmp_path / "gen"))
    line = one_error_line(err)
    assert code == 2 and "key 'rbf.hidden'" in line
    if hidden.lstrip("-").isdigit() and int(hidden) > 1:
        assert str(MAX_HIDDEN) in line
    assert not (tmp_path / "gen").exists()


# 3. --tau-max nan -------------------------------------------------------------------

@pytest.mark.parametrize("extra", [[], ["--controller-impl", "c"], ["--mode", "continuous"]])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "-1"])
def test_3_tau_max_must_be_a_finite_non_negative_number(tmp_path, value, extra):
    code, _, err = cli("simulate", "--tau-max", value, *extra, "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and "key '--tau-max'" in line
    assert not (tmp_path / "run").exists()


# 12. Minor: a stall ---------------------------------------------------------------------------------

def test_12_collocation_stall_prints_one_line_not_the_argument_dump(monkeypatch, capfd):
    import wmr_codegen.sim.runner as runner
    from wmr_codegen import Model
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.sim.scenario import load_scenario

    original = runner.integrator_options
    # One Newton iteration: collocation's rootfinder fails at once, as it does after a long stall.
    monkeypatch.setattr(
        runner, "integrator_options",
        lambda name, chunk, steps: {**original(name, chunk, steps), "rootfinder_options": {"max_iter": 1}},
    )
    model = Model.load()
    res = runner.simulate_continuous(
        model, build_controller(model, load_config()), load_scenario("example1").replace(duration=1.0), integrator="collocation"
    )
    captured = capfd.readouterr()
    assert res.status == "stopped" and "\n" not in res.message and "rootfinder" in res.message
    assert "Input 0" not in captured.err and len(captured.err) < 200, captured.err[:500]
    assert res.t.size >= 1  # what was computed is kept
