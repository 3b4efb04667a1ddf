"""Sweeps: the design, local threads = Dask LocalCluster, resume, divergence, report, a row rerun alone."""
from __future__ import annotations

import json
import shlex

import numpy as np
import pandas as pd
import pytest

import wmr_codegen
from wmr_codegen.cli import main
from wmr_codegen.errors import InputError
from wmr_codegen.sim.sweep.report import rerun_command
from wmr_codegen.sim.sweep.run import CHUNKS, resolve_spec
from wmr_codegen.sim.sweep.spec import design, load_spec

SPEC = """
scenario = "example1"
duration = 1.0
runs = 12
seed = 11
chunk = 2

[[controller]]
name = "proposed"
config = "controller_tuned.toml"

[[controller]]
name = "linear"
config = "controller_tuned.toml"
law = "linear"

[vary]
slip_scale = [0.0, 2.0]
tau_max = [25.0, 35.0]
[vary.params]
m_c = [0.7, 1.3]
I_c = [0.7, 1.3]
[vary.initial_pose]
theta = [-0.3, 0.3]
[vary.tau_dist]
R = [-0.5, 0.5]
[vary.noise]
position = [0.0, 0.005]
wheel_speed = [0.0, 0.1]

[success]
max_abs_e = 5.0
max_abs_tau = 30.0
"""


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("spec") / "small.toml"
    p.write_text(SPEC)
    return p


@pytest.fixture(scope="module")
def local(spec_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweeps") / "local"
    df = wmr_codegen.sweep(spec_file, out, threads=2, progress=False)
    return out, df


def _inputs_and_figures(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=["backend"]).reset_index(drop=True)


def test_the_design_is_seeded_sobol_and_its_prefix_does_not_depend_on_the_total(spec_file):
    spec = resolve_spec(spec_file)
    a, b = design(spec), design(spec)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    bigger = design(spec.with_runs(40))
    assert all(np.array_equal(a[k], bigger[k][: spec.points]) for k in a)
    assert a["m_c_factor"].min() >= 0.7 and a["m_c_factor"].max() <= 1.3 and np.ptp(a["m_c_factor"]) > 0.2
    assert np.all(a["tau_max"] >= 25) and len(set(a["seed"])) == spec.points
    other = design(load_spec(spec_file).__class__(**{**spec.__dict__, "seed": 12}))
    assert not np.array_equal(a["m_c_factor"], other["m_c_factor"])


def test_a_local_sweep_writes_chunks_results_report_and_figures(local):
    out, df = local
    assert len(df) == 12 and list(df["run_id"]) == list(range(12))
    assert set(df["controller"]) == {"proposed", "linear"} and (df["backend"] == "compiled").all()
    assert len(list((out / CHUNKS).glob("*.parquet"))) == 6
    saved = pd.read_parquet(out / "results.parquet")
    pd.testing.assert_frame_equal(saved, df.reset_index(drop=True), check_dtype=False)
    # the inputs are written with the results, as drawn
    assert {"m_c_factor", "I_c_factor", "slip_scale", "tau_max", "initial_pose_theta", "tau_dist_R", "noise_position", "seed"} <= set(df.columns)
    report = (out / "report.md").read_text()
    assert "| proposed |" in report and "| linear |" in report and "success" in report
    for png in ("success_vs_factors.png", "error_heatmap_mass_slip.png", "error_cdf.png"):
        assert (out / png).stat().st_size > 5000 and f"]({png})" in report
    assert report.count("wmr-codegen simulate") == 10


def test_a_dask_local_cluster_gives_the_same_results(spec_file, local, tmp_path):
    _, df = local
    dask_df = wmr_codegen.sweep(spec_file, tmp_path / "dask", workers=2, progress=False, report=False)
    pd.testing.assert_frame_equal(_inputs_and_figures(dask_df), _inputs_and_figures(df))


def test_resume_after_an_interrupt_finishes_the_same_results_and_computes_nothing_twice(spec_file, local, tmp_path):
    _, df = local
    out = tmp_path / "interrupted"
    seen = []

    def interrupt(task):
        seen.append(task.name)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        wmr_codegen.sweep(spec_file, out, threads=2, progress=False, on_chunk=interrupt)
    saved = {p.name: p.stat().st_mtime_ns for p in (out / CHUNKS).glob("*.parquet")}
    assert sorted(saved) == sorted(seen) and not (out / "results.parquet").exists()
    with pytest.raises(InputError, match="--resume"):
        wmr_codegen.sweep(spec_file, out, progress=False)
    again = []
    resumed = wmr_codegen.sweep(spec_file, out, threads=2, progress=False, resume=True, on_chunk=lambda t: again.append(t.name))
    assert len(again) == 4 and not set(again) & set(saved)  # nothing computed twice ...
    assert {n: (out / CHUNKS / n).stat().st_mtime_ns for n in saved} == saved  # ... nor rewritten
    pd.testing.assert_frame_equal(_inputs_and_figures(resumed), _inputs_and_figures(df))
    assert resumed.attrs["computed_chunks"] == 4


def test_resume_refuses_another_spec(spec_file, local, capsys):
    out, _ = local
    assert main(["sweep", "--spec", str(spec_file), "--out", str(out), "--runs", "14", "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "another spec" in err


def test_one_sweep_row_rerun_alone_through_simulate_gives_the_same_numbers(spec_file, local, tmp_path, capsys):
    out, df = local
    spec = resolve_spec(spec_file)
    row = df[(df["controller"] == "linear")].iloc[3]
    assert row["noise_position"] > 0 and row["m_c_factor"] != 1.0
    params = tmp_path / "plant.toml"
    from wmr_codegen.sim.sweep.report import write_params_file

    assert write_params_file(row, wmr_codegen.Model.load().params, params)
    args = shlex.split(rerun_command(row, spec, str(params)))
    args[args.index("--out") + 1] = str(tmp_path / "rerun")
    from wmr_codegen.cli.common import exit_status

    assert main(args[1:] + ["--no-plots"]) == exit_status(row["status"])
    summary = json.loads((tmp_path / "rerun" / "summary.json").read_text())
    assert summary["status"] == row["status"] and summary["message"] == row["message"]  # the same verdict
    for key in ("steady_state_max_abs_e", "rms_e", "steady_state_peak_abs_tau", "tau_variation"):
        a, b = _pair(row, key)
        np.testing.assert_allclose(summary[key], [a, b], rtol=1e-9, atol=1e-12)
    for key in ("peak_tau_commanded", "saturated_fraction", "zeta1_min", "final_gamma_hat", "final_W_hat_fro", "clipped_fraction", "gain_drift"):
        np.testing.assert_allclose(summary[key], row[key], rtol=1e-9, atol=1e-12)


def _pair(row, key):
    suffix = ("1", "2") if key in ("steady_state_max_abs_e", "rms_e") else ("R", "L")
    return row[f"{key}_{suffix[0]}"], row[f"{key}_{suffix[1]}"]


def test_a_diverging_run_is_recorded_with_its_stop_time_and_the_sweep_goes_on(tmp_path):
    spec = tmp_path / "div.toml"
    spec.write_text(SPEC.replace("runs = 12", "runs = 8").replace("m_c = [0.7, 1.3]", "m_c = [0.7, 1.3]\nb = [0.0001, 0.001]")
                    .replace('[[controller]]\nname = "linear"\nconfig = "controller_tuned.toml"\nlaw = "linear"\n', ""))
    df = wmr_codegen.sweep(spec, None, progress=False)
    stopped = df[df["status"] == "stopped"]
    assert len(df) == 8 and 0 < len(stopped) < 8
    assert (stopped["t_reached"] < 1.0).all() and stopped["message"].str.contains("non-finite").all()
    assert not stopped["success"].any()


def test_bad_specs_get_one_line_and_exit_2(tmp_path, capsys):
    for text, words in (
        (SPEC.replace("m_c = [0.7, 1.3]", "m_k = [0.7, 1.3]"), ("vary.params.m_k", "unknown")),
        (SPEC.replace("slip_scale = [0.0, 2.0]", "slip_scale = [2.0, 0.0]"), ("vary.slip_scale", "lo <= hi")),
        (SPEC.replace("runs = 12", "runs = 0"), ("'runs'", "at least 1")),
        (SPEC.replace("[success]\nmax_abs_e = 5.0\n", "[success]\n"), ("success.max_abs_e", "missing")),
    ):
        spec = tmp_path / "bad.toml"
        spec.write_text(text)
        assert main(["sweep", "--spec", str(spec), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "bad.toml" in err and all(w in err for w in words), err
        assert not (tmp_path / "o").exists()


def test_the_packaged_specs_load():
    for name in ("robustness", "postures"):
        spec = resolve_spec(name)
        assert spec.runs >= 400 and len(spec.controllers) >= 3 and spec.swept()
        assert spec.success["max_tau_variation"] <= 1.0 and spec.success["max_saturated_fraction"] == 0.0
    rob = resolve_spec("robustness")
    # Realistic sensors (issue 14): the lab suite with its numbers swept from near-ideal to the lab's,
    # no white noise, and the lab row of the table as success.
    assert rob.sensors == "lab" and not [k for k in rob.factors if k.startswith("noise_")]
    assert {"m_c_factor", "I_c_factor", "slip_scale", "sensors_fixes_position_sigma", "sensors_fixes_heading_sigma",
            "sensors_gyro_noise_density", "sensors_gyro_bias", "sensors_encoders_counts_per_rev"} <= set(rob.swept())
    assert rob.factors["slip_scale"].a == 0.0 and rob.factors["slip_scale"].b == 2.0
    assert rob.factors["sensors_fixes_position_sigma"].b == 2e-4 and rob.factors["sensors_encoders_counts_per_rev"].a == 4096
    assert rob.success == {"max_abs_e": 0.025, "max_abs_e_2": 0.013, "max_abs_tau": 5.0, "max_saturated_fraction": 0.0,
                           "max_tau_variation": 0.05}


@pytest.mark.slow
def test_the_cli_interrupted_by_sigint_keeps_its_chunks_and_resume_finishes_the_same(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    spec = tmp_path / "longer.toml"
    spec.write_text(SPEC.replace("duration = 1.0", "duration = 4.0").replace("runs = 12", "runs = 40"))
    reference = wmr_codegen.sweep(spec, None, threads=2, progress=False)
    out = tmp_path / "cli"
    cmd = [sys.executable, "-m", "wmr_codegen.cli", "sweep", "--spec", str(spec), "--out", str(out), "--no-progress", "--threads", "1"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 120
    while time.time() < deadline and not list((out / CHUNKS).glob("*.parquet")):
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    kept = {p.name: p.stat().st_mtime_ns for p in (out / CHUNKS).glob("*.parquet")}
    assert proc.returncode == 130 and "--resume" in err and 1 <= len(kept) < 20
    assert not (out / "results.parquet").exists()
    assert main(["sweep", "--spec", str(spec), "--out", str(out), "--resume", "--no-progress"]) == 0
    assert {n: (out / CHUNKS / n).stat().st_mtime_ns for n in kept} == kept
    resumed = pd.read_parquet(out / "results.parquet")
    pd.testing.assert_frame_equal(_inputs_and_figures(resumed), _inputs_and_figures(reference), check_dtype=False)
