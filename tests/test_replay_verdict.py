"""`replay`'s status: ok only when the estimate tracks the log's truth within simulate's estimator bound.

A robot drives a straight line at 0.5 m/s for 0.3 s (encoders and gyro at 1 kHz, lab fixes at
200 Hz, 7 ms late, 0.2 mm of seeded noise, the truth at every row); its replay is ok. The same log
with the truth moved, with the firmware started far away, without fixes, or without truth is not,
and says why with simulate's exit status.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import wmr_codegen
from wmr_codegen.cli import main
from wmr_codegen.replay.log import read_csv
from wmr_codegen.replay.run import replay
from wmr_codegen.sensors.suite import load_suite
from wmr_codegen.sim.verdict import estimator_bound

SPEED = 0.5  # m/s
HEAD = "t[s],enc_R[rad],enc_L[rad],gyro[rad/s],fix_time[s],fix_x[m],fix_y[m],fix_theta[rad]"
TRUTH_HEAD = ",true_x[m],true_y[m],true_theta[rad]"


def straight_log(truth_offset: float = 0.0, fixes: bool = True, truth: bool = True, n: int = 300) -> str:
    r = wmr_codegen.Model.load().params["r"]
    rng = np.random.default_rng(5)
    rows = [HEAD + (TRUTH_HEAD if truth else "")]
    for k in range(n):
        t = k * 1e-3
        row = [repr(t), repr(SPEED * t / r), repr(SPEED * t / r), "0.0"]
        if fixes and k % 5 == 0:
            tau = t - 0.007
            nx, ny, nth = rng.standard_normal(3) * [2e-4, 2e-4, 2e-3]
            row += [repr(tau), repr(float(SPEED * tau + nx)), repr(float(ny)), repr(float(nth))]
        else:
            row += ["", "", "", ""]
        if truth:
            row += [repr(SPEED * t + truth_offset), "0.0", "0.0"]
        rows.append(",".join(row))
    return "\n".join(rows) + "\n"


def run_cli(tmp_path, text: str, *extra: str) -> tuple[int, dict]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    log, out = tmp_path / "log.csv", tmp_path / "out"
    log.write_text(text)
    code = main(["replay", "--log", str(log), "--out", str(out), "--no-plots", *extra])
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    return code, summary


def test_a_log_that_tracks_is_ok_by_simulates_estimator_bound_for_the_truths_speed(tmp_path):
    p = tmp_path / "log.csv"
    p.write_text(straight_log())
    suite = load_suite("lab")
    s = replay(read_csv(p), suite, engine="double").summary
    assert s["status"] == "ok", s["message"]
    assert s["truth_speed"] == pytest.approx(SPEED, rel=1e-9)
    # the bound is sim.verdict's, the suite's figures at the latency the log measures (7 ms, to rounding)
    assert s["estimator_bound"] == pytest.approx(estimator_bound(suite, s["truth_speed"]), rel=1e-12)
    assert s["rms_position_error"] < 0.1 * s["estimator_bound"]


@pytest.mark.parametrize("case", ["truth 1 m off", "initial pose 10 m off"])
def test_an_estimate_far_from_the_truth_is_estimator_diverged_exit_3(case, tmp_path, capsys):
    text = straight_log(truth_offset=1.0) if case == "truth 1 m off" else straight_log()
    extra = ["--initial-pose=10,0,0"] if case == "initial pose 10 m off" else []
    code, s = run_cli(tmp_path, text, *extra)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3 and s["status"] == "estimator_diverged", s.get("message")
    assert s["rms_position_error"] > s["estimator_bound"]
    assert len(err) == 1 and "estimator_diverged" in err[0] and "above" in err[0], err


def test_a_log_whose_fixes_were_never_fused_says_so(tmp_path, capsys):
    code, s = run_cli(tmp_path, straight_log(fixes=False))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3 and s["status"] == "fixes_not_fused" and s["fixes_fused"] == 0, s.get("message")
    assert len(err) == 1 and "dead reckoning" in err[0]


def test_a_log_without_truth_cannot_be_judged(tmp_path, capsys):
    code, s = run_cli(tmp_path, straight_log(truth=False))
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3 and s["status"] == "no_truth" and s["fixes_fused"] > 50, s.get("message")
    assert s["estimator_bound"] is None and "rms_position_error" not in s
    assert len(err) == 1 and "cannot be judged" in err[0]


def test_a_fix_of_zero_deviation_leaves_nees_undefined_not_a_traceback(tmp_path, capsys):
    """position_sigma = 0 (simulate accepts it): P's position block collapses, NEES is not defined there."""
    suite = tmp_path / "zero.toml"
    lab = (Path(wmr_codegen.__file__).parent / "data" / "sensors" / "lab.toml").read_text()
    assert "position_sigma = 2.0e-4" in lab
    suite.write_text(lab.replace("position_sigma = 2.0e-4", "position_sigma = 0"))
    code, s = run_cli(tmp_path, straight_log(), "--sensors", str(suite))
    capsys.readouterr()
    assert code == 0 and s["status"] == "ok" and s["nees_undefined_samples"] > 0, s.get("message")
    assert s["nees_count"] == 0 or s["nees_mean"] > 0  # NEES of a positive definite P is positive


@pytest.mark.parametrize("option", [["--latency", "1"], ["--rate", "1e9"]])
def test_a_latency_too_long_for_the_grid_is_blamed_on_the_option(option, tmp_path, capsys):
    code, _ = run_cli(tmp_path, straight_log(n=20), *option)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and f"command line: key '{option[0]}'" in err[0], err
    assert "lab.toml" not in err[0]


# A suite the random fuzz drew (15 Hz fixes of 1.3 um, 37 % lost, 7.5 % outliers of 2.3 m, a 16-count
# encoder, a 0.39 rad/s gyro bias): simulate's estimate diverges on the figure eight.
RANDOM_SUITE = """kind = "raw"
[encoders]
counts_per_rev = 16
[gyro]
noise_density = 0.0010395100720191988
bias = 0.3868621596148428
bias_walk = 2.445128109039905e-06
[fixes]
rate = 15.213935110000078
position_sigma = 1.2985446363624262e-06
heading_sigma = 0.02558235865765577
latency = 0.0
dropout = 0.3745630749282548
[faults]
outage_start = 0.8402310336479869
outage_length = 0.0008706909587516409
outage_period = 0.0
outlier_probability = 0.0750734041171317
outlier_size = 2.272182332337559
"""


def test_simulate_and_the_replay_of_its_log_agree_that_the_estimate_diverged(tmp_path):
    from wmr_codegen.replay.log import from_frames

    path = tmp_path / "random.toml"
    path.write_text(RANDOM_SUITE)
    run = wmr_codegen.simulate("figure_eight", sensors=path, duration=1.0, tau_max=30, seed=27, tracking_bound=(0.05, 0.05))
    assert run.summary["status"] == "estimator_diverged"
    res = run.result
    rp = replay(from_frames(res.t, res.frames, 0, True, res.x[:3], res.tau), load_suite(path), engine="casadi")
    s = rp.summary
    assert s["status"] == "estimator_diverged" and s["rms_position_error"] > s["estimator_bound"], s["message"]


def test_nees_and_nis_are_not_defined_where_the_covariance_is_singular_and_never_negative():
    from wmr_codegen.replay.consistency import nees, nis_figures

    e = np.array([[1e-3, 1e-3, 1e-3], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    P = np.stack([np.diag([1e-6, 1e-6, 1e-4]), np.diag([0.0, 1e-6, 1e-4]), np.diag([1e-6, 1e-6, 1e-4])])
    P[2, 0, 0] = 1e-16  # resolved in double, not in float32
    double = nees(e.copy(), P, np.zeros((3, 3)))
    single = nees(e.copy(), P, np.zeros((3, 3)), float(np.finfo(np.float32).eps))
    assert double[0] == pytest.approx(1.0) and np.isnan(double[1]) and double[2] == pytest.approx(1e10)
    assert single[0] == pytest.approx(1.0) and np.isnan(single[1]) and np.isnan(single[2])
    f = nis_figures(np.array([1.0, 2.0, np.inf, np.nan]), 2)
    assert f["nis_count"] == 2 and f["nis_undefined_count"] == 2 and f["nis_mean"] == 1.5


# -- the second fuzz: the bound is not the bad log's to set ---------------------------------------

def _with_truth_cell(text: str, row: int, value: float) -> str:
    lines = text.split("\n")
    cells = lines[row].split(",")
    cells[-3] = repr(value)
    lines[row] = ",".join(cells)
    return "\n".join(lines)


def test_one_wrong_truth_cell_does_not_raise_the_bound(tmp_path):
    """The truth's speed is a high quantile of its windowed speeds: one cell 50 m off set the bound
    to 150 m (the largest) and the replay said ok at 1.6 m RMS."""
    _, clean = run_cli(tmp_path / "a", straight_log())
    code, s = run_cli(tmp_path / "b", _with_truth_cell(straight_log(), 150, 50.0))
    assert s["estimator_bound"] == pytest.approx(clean["estimator_bound"], rel=0.05)
    assert s["status"] == "estimator_diverged" and code == 3


def test_the_bound_takes_the_latency_the_log_measures_not_the_option(tmp_path):
    """--latency tells the firmware; the bound is what the log's sensors justify (arrival - fix_time)."""
    _, clean = run_cli(tmp_path / "a", straight_log())
    code, s = run_cli(tmp_path / "b", straight_log(), "--latency", "0.2")
    assert s["estimator_bound"] == pytest.approx(clean["estimator_bound"])
    assert (s["status"] == "ok") == (s["rms_position_error"] <= s["estimator_bound"]) and code == (0 if s["status"] == "ok" else 3)


def test_the_bound_is_never_above_a_metre(tmp_path):
    slow = tmp_path / "slow.toml"
    slow.write_text(Path(load_suite("lab").source).read_text().replace("rate = 200.0", "rate = 1e-3"))
    _, s = run_cli(tmp_path / "a", straight_log(), "--sensors", str(slow))
    assert s["estimator_bound"] is None or s["estimator_bound"] <= 1.0


def test_truth_columns_empty_in_every_row_are_no_truth_not_a_traceback(tmp_path):
    text = "\n".join(ln if i == 0 else ln.rsplit(",", 3)[0] + ",,," for i, ln in enumerate(straight_log().split("\n")) if ln)
    code, s = run_cli(tmp_path, text + "\n")
    assert code == 3 and s["status"] == "no_truth"


def test_estimate_csv_has_a_name_for_every_column(tmp_path):
    run_cli(tmp_path, straight_log())
    rows = (tmp_path / "out" / "estimate.csv").read_text().splitlines()
    assert len({len(r.split(",")) for r in rows}) == 1, (rows[0], rows[1])


def _fix_clock_off(text: str, offset: float) -> str:
    """The fixes' timestamps `offset` s early, their positions unchanged: a clock offset of the fix source."""
    lines = text.split("\n")
    out = [lines[0]]
    for ln in lines[1:]:
        cells = ln.split(",")
        if len(cells) > 4 and cells[4]:
            cells[4] = repr(float(cells[4]) - offset)
        out.append(",".join(cells))
    return "\n".join(out)


def test_a_fix_clock_that_is_off_does_not_widen_the_bound(tmp_path):
    """The bound takes the smaller of the firmware's latency and the log's measured delay: the log's alone
    widened the bound with the very error a wrong fix clock causes (third fuzz: ok at 0.8 m RMS)."""
    _, clean = run_cli(tmp_path / "a", straight_log(n=600))
    code, s = run_cli(tmp_path / "b", _fix_clock_off(straight_log(n=600), 0.2))
    assert s["estimator_bound"] == pytest.approx(clean["estimator_bound"])
    assert (s["status"] == "ok") == (s["rms_position_error"] <= s["estimator_bound"]) and code == (0 if s["status"] == "ok" else 3)
