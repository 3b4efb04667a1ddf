"""`wmr-codegen tune` refuses a bad option before it writes anything, blaming the option (or the user's
file and key), never its own generated files; a damaged study journal is one line too."""
from __future__ import annotations

import pytest

pytest.importorskip("optuna")

from _badinput import cli, one_error_line  # noqa: E402

# Small and fast: the refusals come before any run (the search is never reached, see no_search).
BASE = ["--trials", "2", "--points", "1", "--certificate-runs", "500", "--no-progress", "--scenario", "example1"]


class ReachedTheSearch(Exception):
    pass


@pytest.fixture
def no_search(monkeypatch):
    """A command that gets as far as the search's evaluator was not refused: stop it there, at once."""
    import wmr_codegen.tune.run as tune_run

    def refuse(*_a, **_k):
        raise ReachedTheSearch

    monkeypatch.setattr(tune_run, "Evaluator", refuse)


@pytest.mark.parametrize("argv, option", [
    (["--duration", "nan"], "--duration"),
    (["--duration", "0"], "--duration"),  # not "the scenario's own 40 s"
    (["--duration", "1e9"], "--duration"),  # beyond the sample limit
    (["--seed", "-1"], "--seed"),
    (["--certificate-seed", "-1"], "--certificate-seed"),
    (["--mass", "0:1"], "--mass"),
    (["--mass", "1:1e300"], "--mass"),
    (["--inertia", "0:0"], "--inertia"),
    (["--slip", "0:1e9"], "--slip"),
    (["--rate", "1e9"], "--rate"),
    (["--tau-max", "inf"], "--tau-max"),
    (["--scenario", "nosuch"], "--scenario"),
    (["--knobs="], "--knobs"),
    (["--knobs", "Lambda,Lambda"], "--knobs"),
])
def test_a_bad_option_is_refused_naming_it_and_leaves_no_directory(tmp_path, no_search, argv, option):
    out = tmp_path / "t"
    code, _, err = cli("tune", "--out", str(out), *BASE, *argv)
    line = one_error_line(err)
    assert code == 2
    assert line.startswith(f"wmr-codegen: error: command line: key '{option}'"), line
    assert "spec.toml" not in line and str(out) not in line
    assert not out.exists()  # the corrected command is not told "holds a search already"


def test_the_corrected_command_runs_after_a_refusal_in_an_empty_directory(tmp_path, no_search):
    out = tmp_path / "t"
    out.mkdir()
    assert cli("tune", "--out", str(out), *BASE, "--duration", "nan")[0] == 2
    assert list(out.iterdir()) == []
    with pytest.raises(ReachedTheSearch):  # neither "holds a search already" nor "started with other inputs"
        cli("tune", "--out", str(out), *BASE, "--duration", "1")
    with pytest.raises(ReachedTheSearch):
        cli("tune", "--out", str(out), *BASE, "--duration", "1", "--resume")


def test_a_missing_compare_file_is_refused_before_the_search(tmp_path, no_search):
    out = tmp_path / "t"
    code, _, err = cli("tune", "--out", str(out), *BASE, "--duration", "1", "--compare", str(tmp_path / "nonexistent.toml"))
    line = one_error_line(err)
    assert code == 2 and str(tmp_path / "nonexistent.toml") in line and "certificate.toml" not in line
    assert not out.exists()


@pytest.mark.parametrize("body, key", [
    ("max_abs_e = [1e300, 1e300]\nmax_abs_tau = 1e300\nmax_saturated_fraction = 1.0\nmax_tau_variation = 1e300\n", "max_abs_e"),
    ("max_abs_e = 0.05\nmax_abs_tau = 1e300\n", "max_abs_tau"),
    ('max_abs_e = "small"\n', "max_abs_e"),  # its bad value, not the max_abs_tau it also lacks
])
def test_a_bad_bounds_file_is_blamed_on_its_own_key(tmp_path, no_search, body, key):
    bounds = tmp_path / "bounds.toml"
    bounds.write_text(body)
    out = tmp_path / "t"
    code, _, err = cli("tune", "--out", str(out), *BASE, "--duration", "1", "--bounds", str(bounds))
    assert code == 2
    assert one_error_line(err).startswith(f"wmr-codegen: error: {bounds}: key '{key}':"), err
    assert not out.exists()


def test_resume_on_a_truncated_study_journal_is_one_line_naming_it(tmp_path):
    from wmr_codegen.tune import Request, tune

    req = Request(robot=None, scenarios=("example1",), sensors="ideal", estimator="ekf", rate=1000.0, tau_max=None,
                  bounds="ideal", start=None, mass=(0.7, 1.3), inertia=(0.7, 1.3), slip=(0.0, 1.0), points=1, seed=3, trials=2,
                  timeout_min=None, sampler="cmaes", certificate_runs=500, certificate_seed=None, knobs=("Lambda", "Q"), duration=1.0)
    out = tmp_path / "t"
    tune(req, out, progress=False, say=lambda *_: None, certify=False)
    journal = out / "study.journal"
    data = journal.read_bytes()
    journal.write_bytes(data[: len(data) // 2])  # as a kill mid-write, or a full disk, leaves it
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    code, _, err = cli("tune", "--out", str(out), "--sensors", "ideal", "--bounds", "ideal", "--scenario", "example1",
                       "--duration", "1", "--points", "1", "--seed", "3", "--trials", "2", "--slip", "0:1", "--knobs", "Lambda,Q",
                       "--certificate-runs", "500", "--no-progress", "--resume")
    line = one_error_line(err)
    assert code == 2 and line.startswith(f"wmr-codegen: error: {journal}:"), line
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before  # nothing lost or rewritten


def test_a_missing_robot_table_is_refused_before_anything_is_written(tmp_path, no_search):
    out, table = tmp_path / "t", tmp_path / "nonexistent.toml"
    code, _, err = cli("tune", "--out", str(out), *BASE, "--duration", "1", "--robot", str(table))
    assert code == 2 and one_error_line(err).startswith(f"wmr-codegen: error: {table}:"), err
    assert not out.exists()


def test_a_scenario_file_relative_to_where_the_command_runs_is_found(tmp_path, monkeypatch):
    """The search's specs live in DIR/search: they name a user's scenario file by its absolute path."""
    from wmr_codegen.controller.config import data_path
    from wmr_codegen.tune.problem import Evaluator

    def refuse(*_a, **_k):
        raise ReachedTheSearch

    monkeypatch.setattr(Evaluator, "evaluate", refuse)  # its specs are loaded, as the search loads them; no run

    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.toml").write_text(data_path("scenarios/figure_eight.toml").read_text())
    with pytest.raises(ReachedTheSearch):  # not "search/spec.toml: key 'scenario': no such file"
        cli("tune", "--out", "t", "--trials", "2", "--points", "1", "--no-progress", "--duration", "1", "--scenario", "mine.toml")


def test_a_rate_whose_fix_delay_is_too_long_is_refused_before_anything_is_written(tmp_path):
    """The suite's latency x --rate over the delay line's limit names --rate, and --out is not created
    (third fuzz: it named the packaged lab.toml and left a search that blocked the corrected command)."""
    from wmr_codegen.cli import main

    out = tmp_path / "t"
    code = main(["tune", "--out", str(out), "--trials", "1", "--points", "1", "--duration", "0.5", "--certificate-runs", "500",
                 "--scenario", "example1", "--rate", "1.000001e6", "--no-progress"])
    assert code == 2 and not out.exists()
