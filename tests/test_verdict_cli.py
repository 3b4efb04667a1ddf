"""A run that does not track says so, on the command line: each exit status with its one line on
stderr, an infeasible run refused (or run under --allow-infeasible), the same verdict from the
compiled loop, the C controller in the loop and the continuous mode, and the 20 ms lab suite that
used to end `ok` (tests/test_verdict_sweep.py: a sweep's rows)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from _badinput import cli, one_error_line
from wmr_codegen.cli.common import EXIT_BAD_INPUT, EXIT_NOT_TRACKING, EXIT_OK, EXIT_RUN_FAILED
from wmr_codegen.controller.config import data_path

LAB = (Path(__file__).resolve().parents[1] / "wmr_codegen/data/sensors/lab.toml").read_text()


def _simulate(tmp_path: Path, *args: str) -> tuple[int, dict | None, str]:
    out = tmp_path / "run"
    code, _, err = cli("simulate", *args, "--no-plots", "--out", str(out))
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").is_file() else None
    return code, summary, err


def _verdict_line(err: str) -> str:
    """The last line of stderr: the verdict's (the progress line comes before it)."""
    return err.strip("\n").split("\n")[-1]


def test_a_run_that_tracks_exits_0_with_no_verdict_line(tmp_path):
    code, s, err = _simulate(tmp_path, "--tau-max", "30", "--duration", "10")
    assert code == EXIT_OK and s["status"] == "ok", s["message"]
    assert "did not track" not in err and "stopped" not in err
    assert s["steady_state_max_abs_e"][0] <= 0.025 and s["steady_state_max_abs_e"][1] <= 0.013
    assert s["tracking_bound"] == [0.025, 0.013] and s["feasible"] is True


@pytest.mark.parametrize("args,status,fragment", [
    # the robot still catching up at the wheel-speed bound
    (("--tau-max", "30", "--duration", "4"), "wheel_speed_bound", "held v_d in 44.4 % of the steady state"),
    # no wheel-speed bound, a 5 N m limit: the torque at the limit all along
    (("--config", "NOCAP", "--tau-max", "5", "--duration", "10"), "torque_limit", "at the 5 N m limit in 100 %"),
    # a run that tracks to 7 mm, judged against 1 mm
    (("--tau-max", "30", "--duration", "10", "--tracking-bound", "0.001"), "above_bound", "above the tracking bound [0.001, 0.001] m"),
    (("--slip-scale", "1.8", "--tau-max", "30", "--duration", "10", "--allow-infeasible"), "infeasible",
     "judged infeasible before the run"),
])
def test_a_run_that_does_not_track_exits_3_with_one_line_saying_why(tmp_path, args, status, fragment):
    if "NOCAP" in args:
        cfg = tmp_path / "nocap.toml"
        import re

        text, n = re.subn(r"(?m)^v_max_rel = \S+", "v_max = 0.0", data_path("controller_smooth.toml").read_text())
        assert n == 1  # the default's wheel-speed bound, in the robot's units, replaced by none
        cfg.write_text(text)
        args = tuple(str(cfg) if a == "NOCAP" else a for a in args)
    code, s, err = _simulate(tmp_path, *args)
    line = _verdict_line(err)
    assert code == EXIT_NOT_TRACKING and s["status"] == status, (code, s["status"], s["message"])
    assert line == f"wmr-codegen: example1 did not track ({status}): {s['message']}" and fragment in line, line


def test_a_run_that_stops_exits_1_with_one_line(tmp_path):
    thin = tmp_path / "thin.toml"
    thin.write_text(data_path("table1.toml").read_text().replace("b = 0.3 ", "b = 1e-4 "))
    code, s, err = _simulate(tmp_path, "--params", str(thin), "--slip-scale", "2", "--tau-max", "30", "--duration", "0.5",
                             "--allow-infeasible")
    assert code == EXIT_RUN_FAILED and s["status"] == "stopped" and not s["finished"]
    assert _verdict_line(err).startswith("wmr-codegen: example1 stopped: non-finite state at t = ")


def test_an_infeasible_run_is_refused_naming_what_cannot_be_followed_and_by_how_much(tmp_path):
    code, _, err = cli("simulate", "--slip-scale", "1.8", "--tau-max", "30", "--no-plots", "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == EXIT_BAD_INPUT and "example1.toml: key 'target': cannot be followed" in line, line
    assert "slip x1.8" in line and "rad/s of a wheel" in line and "% above the wheel-speed bound 15 rad/s" in line, line
    assert "guard.v_max of controller_smooth.toml" in line and "--allow-infeasible" in line, line
    assert not (tmp_path / "run").exists()


def test_a_torque_the_drive_cannot_give_is_refused_naming_the_option(tmp_path):
    """1 N m of Coulomb friction on each wheel under a 0.8 N m limit (tests/test_feasibility.py's torque case)."""
    heavy = tmp_path / "friction.toml"
    heavy.write_text(data_path("table1.toml").read_text() + "friction_coulomb_R = 1.0\nfriction_coulomb_L = 1.0\n")
    code, _, err = cli("simulate", "--params", str(heavy), "--slip-scale", "0.5", "--tau-max", "0.8", "--duration", "2",
                       "--no-plots", "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == EXIT_BAD_INPUT and "of the torque available" in line and "(--tau-max)" in line, line


def test_a_robot_whose_top_speed_is_too_low_is_refused_naming_its_table_and_key(tmp_path):
    slow = tmp_path / "slow.toml"
    slow.write_text(data_path("table1.toml").read_text() + "motor_top_speed = 8.0\n")
    code, _, err = cli("simulate", "--params", str(slow), "--tau-max", "30", "--duration", "10", "--no-plots",
                       "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == EXIT_BAD_INPUT and "0.9 x motor_top_speed of slow.toml" in line, line


def test_the_exit_codes_are_in_the_help(capsys):
    for args in (["--help"], ["simulate", "--help"], ["pil", "--help"]):
        code, out, _ = cli(*args)
        assert code == 0 and "exit status:" in out and "did not track" in out and "bad input" in out, args


def test_a_bad_tracking_bound_is_refused(tmp_path):
    for value in ("0", "-1", "nan", "0.1,0.2,0.3", "x"):
        code, _, err = cli("simulate", "--tracking-bound", value, "--out", str(tmp_path / "run"))
        assert code == EXIT_BAD_INPUT and "key '--tracking-bound'" in one_error_line(err), (value, err)


def test_a_scenario_states_its_own_tracking_bound(tmp_path):
    sc = tmp_path / "loose.toml"
    sc.write_text(data_path("scenarios/example1.toml").read_text().replace("tracking_bound = [0.025, 0.013]", "tracking_bound = 1.0"))
    code, s, _ = _simulate(tmp_path, "--scenario", str(sc), "--tau-max", "30", "--duration", "4")
    assert s["tracking_bound"] == [1.0, 1.0] and s["status"] == "ok" and code == EXIT_OK
    sc.write_text(data_path("scenarios/example1.toml").read_text().replace("tracking_bound = [0.025, 0.013]", "tracking_bound = [0.1, 0]"))
    code, _, err = cli("simulate", "--scenario", str(sc), "--out", str(tmp_path / "other"))
    assert code == EXIT_BAD_INPUT and "key 'tracking_bound'" in one_error_line(err)


# The regression: the lab suite with a 20 ms fix latency ended `ok` with an estimate thousands of metres off.

@pytest.mark.parametrize("impl", ["casadi", "c-float"])
def test_the_lab_suite_at_20_ms_latency_does_not_end_ok(tmp_path, impl):
    suite = tmp_path / "lab20ms.toml"
    suite.write_text(LAB.replace("latency = 0.007 ", "latency = 0.02  "))
    code, s, err = _simulate(tmp_path, "--sensors", str(suite), "--duration", "2", "--controller-impl", impl)
    assert s["status"] != "ok" and code == EXIT_NOT_TRACKING, s["message"]
    assert _verdict_line(err).startswith(f"wmr-codegen: example1 did not track ({s['status']}): ")
    assert s["estimator_bound"] == pytest.approx(3 * (2e-4 + 0.5 * (0.02 + 0.005)))
    if not s["estimator_rms_position_error"] <= s["estimator_bound"]:  # today's EKF: 8.6e3 m (casadi), 5.6e4 m (float)
        assert s["status"] == "estimator_diverged" and "the lab20ms sensors justify" in s["message"]


def test_the_c_controller_in_the_loop_gives_the_compiled_loop_s_verdict(tmp_path):
    """SIL (the exported C, double and float32) and the compiled CasADi loop: the same status, on a
    run that tracks and one that does not."""
    for duration, expected in (("10", "ok"), ("6", "wheel_speed_bound")):
        seen = {}
        for impl in ("casadi", "c", "c-float"):
            code, s, _ = _simulate(tmp_path, "--tau-max", "30", "--duration", duration, "--controller-impl", impl)
            seen[impl] = s["status"]
            assert code == (EXIT_OK if expected == "ok" else EXIT_NOT_TRACKING)
        assert set(seen.values()) == {expected}, seen


def test_the_continuous_mode_is_judged_too(tmp_path):
    code, s, err = _simulate(tmp_path, "--mode", "continuous", "--duration", "2", "--tau-max", "30")
    assert code == EXIT_NOT_TRACKING and s["status"] in ("wheel_speed_bound", "above_bound", "torque_limit"), s["message"]
    assert _verdict_line(err).startswith("wmr-codegen: example1 did not track (")
