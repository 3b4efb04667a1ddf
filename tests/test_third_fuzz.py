"""Regressions of the third fuzz of the command line (docs/DECISIONS.md, "Input limits found by
the third fuzz"): each input here ended in a traceback, a silent acceptance or a wrong blame."""
from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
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



def test_a_sweep_status_never_means_more_than_a_metre(tmp_path):
    """Without a tracking_bound a sweep judges its status against [success] max_abs_e: that stays the
    spec's own success criterion, but the status bound is at most 1 m (its rerun line passes it to simulate)."""
    from wmr_codegen.sim.sweep.judge import status_bound
    from wmr_codegen.sim.sweep.spec import load_spec

    spec = tmp_path / "spec.toml"
    spec.write_text('scenario = "example1"\nruns = 2\n[[controller]]\nname = "proposed"\n'
                    '[success]\nmax_abs_e = [5.0, 0.5]\nmax_abs_tau = 30.0\n')
    s = load_spec(spec)
    assert s.status_bound() == (1.0, 0.5) == status_bound(s.to_json())
    assert s.success["max_abs_e"] == 5.0  # success keeps the spec's own bound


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


# --- [estimator] wheel_bandwidth beyond the observer's stability limit -------------------------

def _wheel_config(tmp_path: Path, bandwidth: float) -> Path:
    f = tmp_path / f"wb_{bandwidth:g}.toml"
    f.write_text((REPO / "wmr_codegen/data/controller_smooth.toml").read_text() + f"\n[estimator]\nwheel_bandwidth = {bandwidth}\n")
    return f


def test_the_wheel_observer_limit_is_two_over_dt():
    from wmr_codegen.estimator.settings import MAX_WHEEL_BANDWIDTH_DT, check_wheel_bandwidth

    for a in (0.5, 1.0, 1.5, 1.99):  # the error's double pole 1 - a: inside the unit circle
        phi = np.array([[1 - 2 * a, 1.0], [-a * a, 1.0]])
        assert max(abs(np.linalg.eigvals(phi))) < 1
        check_wheel_bandwidth(a * 1000.0, 1000.0, "f", "r")
    for a in (MAX_WHEEL_BANDWIDTH_DT, 3.0, 5.0):
        assert max(abs(np.linalg.eigvals(np.array([[1 - 2 * a, 1.0], [-a * a, 1.0]])))) >= 1
        with pytest.raises(InputError) as exc:
            check_wheel_bandwidth(a * 1000.0, 1000.0, "f.toml", "r")
        assert (exc.value.file, exc.value.key) == ("f.toml", "estimator.wheel_bandwidth")
    check_wheel_bandwidth(5000.0, 4000.0, "f", "r")  # the same bandwidth is fine at a higher rate


def test_the_error_matrix_is_the_firmware_observer():
    """The matrix above is the firmware's observer: one predict step from phi_hat = q + e, w_hat = w + d."""
    import casadi as ca

    from wmr_codegen.estimator.cexport import default_firmware
    from wmr_codegen.estimator.functions import load_functions
    from wmr_codegen.estimator.firmware import state_slices
    from wmr_codegen.sensors.suite import load_suite

    fw = default_firmware(load_functions().functions, load_suite("lab"))
    sl = state_slices(fw.kind, fw.latency)
    n_core = fw.predict.size1_in(0)
    dt, a = 1e-3, 1.5
    params = np.zeros(fw.predict.size1_in(3))
    params[9] = a / dt
    core = np.zeros(n_core)
    core[sl["started"]] = 1.0
    core[sl["phi_hat"]] = [0.01, 0.0]  # the estimate 0.01 rad ahead of the reading 0
    frame = np.zeros(fw.predict.size1_in(1))
    pred = np.array(ca.DM(fw.predict(core, frame, np.zeros(3), params, dt)[0])).ravel()
    e_next = pred[sl["phi_hat"]][0], dt * pred[sl["w_hat"]][0]
    assert e_next == pytest.approx(((1 - 2 * a) * 0.01, -a * a * 0.01))


def test_simulate_refuses_an_unstable_wheel_bandwidth_naming_the_file(tmp_path, capsys):
    cfg = _wheel_config(tmp_path, 5000)
    code = main(["simulate", "--scenario", "figure_eight", "--sensors", "lab", "--config", str(cfg), "--duration", "0.5",
                 "--no-plots", "--out", str(tmp_path / "out")])
    line = one_line(capsys)
    assert code == 2 and f"{cfg}: key 'estimator.wheel_bandwidth': 5000 rad/s at 1000 Hz" in line
    assert "wheel_bandwidth < 2 x rate = 2000 rad/s" in line and not (tmp_path / "out").exists()
    import wmr_codegen

    with pytest.raises(InputError) as exc:
        wmr_codegen.simulate("figure_eight", config=cfg, sensors="lab", duration=0.5)
    assert (exc.value.file, exc.value.key) == (str(cfg), "estimator.wheel_bandwidth")


def test_generate_refuses_to_write_firmware_with_an_unstable_observer(tmp_path, capsys):
    cfg = _wheel_config(tmp_path, 1e5)
    assert main(["generate", "--config", str(cfg), "--out", str(tmp_path / "gen"), "--quiet"]) == 2
    assert f"{cfg}: key 'estimator.wheel_bandwidth': 100000 rad/s at 1000 Hz" in one_line(capsys)
    assert not (tmp_path / "gen").exists()


def test_a_sweep_of_raw_sensors_refuses_an_unstable_observer(tmp_path):
    from wmr_codegen.sim.sweep.spec import load_spec

    cfg = _wheel_config(tmp_path, 2500)
    spec = tmp_path / "spec.toml"
    spec.write_text(f'scenario = "figure_eight"\nruns = 2\nsensors = "lab"\n[[controller]]\nname = "p"\nconfig = "{cfg}"\n'
                    '[success]\nmax_abs_e = 0.05\nmax_abs_tau = 30.0\n')
    with pytest.raises(InputError) as exc:
        load_spec(spec)
    assert (exc.value.file, exc.value.key) == (str(cfg), "estimator.wheel_bandwidth")
    spec.write_text(spec.read_text().replace("runs = 2\n", "runs = 2\nrate = 2000.0\n"))
    load_spec(spec)  # 2500 rad/s is stable at 2 kHz


def test_tune_refuses_an_unstable_start(tmp_path, capsys):
    cfg = _wheel_config(tmp_path, 5000)
    assert main(["tune", "--start", str(cfg), "--trials", "1", "--out", str(tmp_path / "tune")]) == 2
    assert f"{cfg}: key 'estimator.wheel_bandwidth'" in one_line(capsys)
    assert not (tmp_path / "tune").exists()


def test_pil_refuses_an_unstable_wheel_bandwidth_before_the_build(tmp_path, capsys):
    from wmr_codegen.pil.toolchain import missing_tools

    if missing_tools():
        pytest.skip(f"{', '.join(missing_tools())} missing")
    cfg = _wheel_config(tmp_path, 5000)
    assert main(["pil", "--sensors", "lab", "--config", str(cfg), "--duration", "0.2", "--out", str(tmp_path / "pil")]) == 2
    assert f"{cfg}: key 'estimator.wheel_bandwidth': 5000 rad/s at 1000 Hz (pil's rate)" in one_line(capsys)


# --- a closed pipe on stdout -------------------------------------------------------------------

class _ClosedPipe:
    """A stdout whose reader has gone: every write and flush meets EPIPE."""

    def write(self, text):
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self):
        raise BrokenPipeError(32, "Broken pipe")


def test_simulate_into_a_closed_pipe_keeps_the_run_and_its_status(tmp_path, monkeypatch, capsys):
    import sys

    out = tmp_path / "run"
    monkeypatch.setattr(sys, "stdout", _ClosedPipe())
    code = main(["simulate", "--scenario", "figure_eight", "--duration", "0.5", "--no-plots", "--out", str(out)])
    monkeypatch.undo()
    summary = json.loads((out / "summary.json").read_text())
    assert code == {"ok": 0, "stopped": 1}.get(summary["status"], 3)  # the run's own status
    assert (out / "manifest.json").is_file() and (out / "timeseries.csv").is_file()
    assert "Traceback" not in capsys.readouterr().err


def _closed_stdout_run(args: list[str], cwd: Path):
    import subprocess
    import sys

    r, w = os.pipe()
    os.close(r)  # the reader has gone before the command writes a byte
    try:
        return subprocess.run([sys.executable, "-m", "wmr_codegen.cli", *args], stdout=w, stderr=subprocess.PIPE,
                              text=True, cwd=cwd, timeout=300)
    finally:
        os.close(w)


def test_a_closed_stdout_is_no_traceback_in_a_real_process(tmp_path):
    r = _closed_stdout_run(["--help"], tmp_path)
    assert (r.returncode, r.stderr) == (0, "")
    r = _closed_stdout_run(["simulate", "--scenario", "figure_eight", "--duration", "0.2", "--no-plots", "--out", "run"], tmp_path)
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr
    status = json.loads((tmp_path / "run" / "summary.json").read_text())["status"]
    assert r.returncode == {"ok": 0, "stopped": 1}.get(status, 3)


# --- the robot's numbers blamed by name; ratings in a plant table ------------------------------

TABLE1 = (REPO / "wmr_codegen/data/table1.toml").read_text()


def test_a_motor_top_speed_out_of_the_controllers_range_names_the_table(tmp_path, capsys):
    table = tmp_path / "fast_motor.toml"
    table.write_text(TABLE1 + "motor_top_speed = 1e6\n")
    assert main(["simulate", "--params", str(table), "--duration", "0.2", "--no-plots", "--out", str(tmp_path / "o")]) == 2
    line = one_line(capsys)
    assert f"{table}: key 'motor_top_speed': gives the controller a top-speed scale of 1.2e+06 rad/s" in line
    assert "rbf.input_scale must be from" in line


def _model_with_torque_limit(tmp_path: Path, value: float) -> Path:
    model = tmp_path / f"model_{value:g}"
    shutil.copytree(REPO / "generated", model, ignore=shutil.ignore_patterns("__pycache__"))
    manifest = json.loads((model / "manifest.json").read_text())
    manifest["ratings"]["torque_limit"] = value
    (model / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return model


def test_a_rated_torque_limit_below_the_magnitude_box_is_refused_in_the_manifest(tmp_path, capsys):
    model = _model_with_torque_limit(tmp_path, 1e-300)
    assert main(["simulate", "--model", str(model), "--duration", "0.2", "--no-plots", "--out", str(tmp_path / "o")]) == 2
    assert f"{model / 'manifest.json'}: key 'ratings.torque_limit': must be at least 1e-12" in one_line(capsys)


def test_an_infeasible_rated_torque_limit_is_named_as_the_source(tmp_path, capsys):
    model = _model_with_torque_limit(tmp_path, 1e-6)
    assert main(["simulate", "--model", str(model), "--duration", "0.2", "--no-plots", "--out", str(tmp_path / "o")]) == 2
    line = one_line(capsys)
    assert f"(ratings.torque_limit of {model.name}/manifest.json)" in line and "plant.tau_max" not in line


@pytest.mark.parametrize("edit,key", [("torque_limit = 30.0", "torque_limit = 0.01"), ("top_speed = 20.0", "top_speed = 0.5")])
def test_ratings_in_a_plant_table_that_differ_from_the_models_are_refused(tmp_path, capsys, edit, key):
    table = tmp_path / "plant.toml"
    table.write_text(TABLE1.replace(edit, key))
    assert main(["simulate", "--params", str(table), "--duration", "0.2", "--no-plots", "--out", str(tmp_path / "o")]) == 2
    line = one_line(capsys)
    assert f"{table}: key '{key.split()[0]}'" in line and "ratings come from the model" in line
    import tomllib

    import wmr_codegen

    with pytest.raises(InputError, match="ratings come from the model"):
        wmr_codegen.simulate("example1", params=tomllib.loads(table.read_text()), duration=0.2)


def test_a_plant_table_may_repeat_the_models_ratings():
    from wmr_codegen.model import Model
    from wmr_codegen.sim.plant import plant_params

    plant_params(REPO / "wmr_codegen/data/table1.toml", Model.load())  # the README's copy of table1.toml
