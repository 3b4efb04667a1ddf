"""Regressions of the third fuzz of the command line (docs/DECISIONS.md, "Input limits found by
the third fuzz"): each input here ended in a traceback, a silent acceptance or a wrong blame."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from wmr_codegen.cli import main
from wmr_codegen.errors import InputError
from wmr_codegen.tomlio import MAX_NESTING

REPO = Path(__file__).resolve().parents[1]
DEEP = "[" * 5000 + "]" * 5000  # past Python's recursion limit: json.loads raised RecursionError


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


# --- a deeply nested manifest.json -------------------------------------------------------------

def test_read_json_refuses_nesting_beyond_the_limit_naming_the_file(tmp_path):
    from wmr_codegen.tomlio import read_json

    f = tmp_path / "manifest.json"
    for depth, bad in ((5000, True), (MAX_NESTING + 2, True), (MAX_NESTING + 1, False)):  # the root is level 0
        f.write_text("[" * depth + "]" * depth)
        if bad:
            with pytest.raises(InputError, match="nested more than") as exc:
                read_json(f, 1 << 20, "manifest")
            assert exc.value.file == str(f)
        else:
            read_json(f, 1 << 20, "manifest")


@pytest.mark.parametrize("kind,in_place", [("simulate", False), ("replay", False), ("generate", False),
                                           ("frontier", False), ("sweep", True), ("tune", True), ("pil", False)])
def test_an_out_directory_with_a_deep_manifest_is_refused_by_name(tmp_path, kind, in_place):
    from wmr_codegen.fsutil import check_output_dir

    out = tmp_path / "out"
    out.mkdir()
    (out / "manifest.json").write_text(DEEP)
    with pytest.raises(InputError, match="manifest.json: nested more than") as exc:
        check_output_dir(out, kind, in_place=in_place)
    assert "exists and is not a wmr-codegen output directory" in str(exc.value)
    assert (out / "manifest.json").read_text() == DEEP  # nothing touched


def test_simulate_into_an_out_directory_with_a_deep_manifest_exits_2(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "manifest.json").write_text(DEEP)
    assert main(["simulate", "--duration", "0.2", "--no-plots", "--out", str(out)]) == 2
    assert "manifest.json: nested more than" in one_line(capsys)


def test_a_model_folder_with_a_deep_manifest_exits_2_naming_it(tmp_path, capsys):
    model = tmp_path / "model"
    shutil.copytree(REPO / "generated", model, ignore=shutil.ignore_patterns("__pycache__"))
    (model / "manifest.json").write_text(DEEP)
    code = main(["simulate", "--model", str(model), "--duration", "0.2", "--no-plots", "--out", str(tmp_path / "run")])
    line = one_line(capsys)
    assert code == 2 and f"{model / 'manifest.json'}: unreadable manifest (nested more than" in line
    from wmr_codegen.estimator.functions import load_functions

    with pytest.raises(InputError, match="nested more than"):
        load_functions(model)


def test_sweep_resume_on_a_deep_manifest_exits_2(tmp_path, capsys):
    out = tmp_path / "sweep"
    out.mkdir()
    (out / "manifest.json").write_text(DEEP)
    assert main(["sweep", "--spec", "postures", "--runs", "1", "--no-progress", "--resume", "--out", str(out)]) == 2
    assert "manifest.json: nested more than" in one_line(capsys)


# --- a tracking bound of metres ----------------------------------------------------------------

@pytest.mark.parametrize("argv", [
    ["simulate", "--duration", "0.5", "--no-plots", "--tracking-bound", "5"],
    ["simulate", "--duration", "0.5", "--no-plots", "--tracking-bound", "0.02,1.5"],
    ["pil", "--duration", "0.2", "--tracking-bound", "100"],
    ["reproduce", "--tracking-bound", "5"],
])
def test_a_tracking_bound_beyond_a_metre_is_refused_on_the_command_line(tmp_path, capsys, argv):
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    line = one_line(capsys)
    assert "command line: key '--tracking-bound': must be at most 1 m" in line
    assert not (tmp_path / "out").exists()


def test_a_tracking_bound_beyond_a_metre_is_refused_in_every_file_and_the_api(tmp_path):
    import wmr_codegen
    from wmr_codegen.sim.scenario import MAX_TRACKING_BOUND, load_scenario, tracking_bound
    from wmr_codegen.sim.sweep.spec import load_spec

    assert tracking_bound(MAX_TRACKING_BOUND, "f", "k") == (1.0, 1.0)  # the limit itself is a bound
    with pytest.raises(InputError, match="must be at most 1 m") as exc:
        wmr_codegen.simulate("example1", duration=0.2, tracking_bound=2.0)
    assert (exc.value.file, exc.value.key) == ("wmr_codegen.simulate", "tracking_bound")
    sc = tmp_path / "loose.toml"
    sc.write_text((REPO / "wmr_codegen/data/scenarios/example1.toml").read_text()
                  .replace("tracking_bound = [0.025, 0.013]", "tracking_bound = [0.025, 5.0]"))
    with pytest.raises(InputError, match="must be at most 1 m") as exc:
        load_scenario(sc)
    assert (exc.value.file, exc.value.key) == (str(sc), "tracking_bound")
    spec = tmp_path / "spec.toml"
    spec.write_text('scenario = "example1"\nruns = 2\ntracking_bound = 5.0\n[[controller]]\nname = "proposed"\n'
                    '[success]\nmax_abs_e = 0.05\nmax_abs_tau = 30.0\n')
    with pytest.raises(InputError, match="must be at most 1 m") as exc:
        load_spec(spec)
    assert (exc.value.file, exc.value.key) == (str(spec), "tracking_bound")


# --- command-line numbers beyond the scenario files' magnitude limit ---------------------------

@pytest.mark.parametrize("option", ["--noise=1e300,0,0", "--initial-pose=1e300,0,0", "--initial-pose=1e100,0,0",
                                    "--initial-pose=0,0,1e7", "--tau-dist=0,1e7"])
def test_a_vector_option_beyond_1e6_is_refused(tmp_path, capsys, option):
    code = main(["simulate", "--scenario", "figure_eight", "--duration", "0.5", "--no-plots", option,
                 "--out", str(tmp_path / "out")])
    line = one_line(capsys)
    assert code == 2 and f"command line: key '{option.split('=')[0]}': each number must be at most 1e+06" in line


def test_the_replay_initial_pose_has_the_same_limit(tmp_path, capsys):
    log = tmp_path / "sensor_log.csv"
    log.write_text("t\n")
    assert main(["replay", "--log", str(log), "--initial-pose=1e300,0,0", "--out", str(tmp_path / "out")]) == 2
    assert "command line: key '--initial-pose': each number must be at most 1e+06" in one_line(capsys)


@pytest.mark.parametrize("keyword,value", [("noise", (1e300, 0.0, 0.0)), ("initial_pose", (1e100, 0.0, 0.0)),
                                           ("tau_dist", (0.0, -1e7))])
def test_the_api_keywords_have_the_same_limit(keyword, value):
    import wmr_codegen

    with pytest.raises(InputError, match="must be at most 1e\\+06 in magnitude") as exc:
        wmr_codegen.simulate("figure_eight", duration=0.5, **{keyword: value})
    assert (exc.value.file, exc.value.key) == ("wmr_codegen.simulate", keyword)
