"""The closed-loop runner: convergence, agreement between modes, failure handling, SIL, CLI."""
from __future__ import annotations

import json

import numpy as np
import pytest

from wmr_codegen import Model
from wmr_codegen.cli import main
from wmr_codegen.cli.common import EXIT_NOT_TRACKING
from wmr_codegen.controller.config import data_path, load_config, paper_config_path
from wmr_codegen.controller.core import build_controller
from wmr_codegen.sim.runner import simulate_continuous, simulate_sampled, simulate_sil
from wmr_codegen.sim.scenario import load_scenario


@pytest.fixture(scope="module")
def model():
    return Model.load()


@pytest.fixture(scope="module")
def controller(model):
    return build_controller(model, load_config(paper_config_path()))


def test_sampled_mode_converges_to_the_continuous_mode_as_dt_shrinks(model, controller):
    sc = load_scenario("example2").replace(duration=2.0)
    cont = simulate_continuous(model, controller, sc, integrator="cvodes")
    assert cont.status == "finished"
    errs = []
    for rate in (250.0, 1000.0, 4000.0):
        s = simulate_sampled(model, controller, sc, rate=rate)
        idx = [int(np.argmin(np.abs(s.t - t))) for t in cont.t[:-1]]
        errs.append(float(np.abs(s.x[:3, idx] - cont.x[:3, :-1]).max()))
    assert errs[2] < 0.02
    assert errs[0] > 3 * errs[1] > 9 * errs[2] / 1.5  # first order in dt (zero-order hold)


def test_a_failing_integrator_stops_says_why_and_keeps_what_it_computed(model, controller):
    sc = load_scenario("example1").replace(duration=3.0)
    res = simulate_continuous(model, controller, sc, integrator="cvodes", chunk=0.5, max_steps=40)
    assert res.status == "stopped"
    assert "cvodes" in res.message and "CV_TOO_MUCH_WORK" in res.message
    assert res.t_reached < sc.duration
    assert res.t.size >= 1 and np.all(np.isfinite(res.x))
    assert res.t[-1] == res.t_reached


def test_wall_time_cap_stops_a_slow_run(model, controller):
    sc = load_scenario("example1").replace(duration=4.0)
    res = simulate_continuous(model, controller, sc, integrator="rk", chunk=0.5, max_wall_s=0.0)
    assert res.status == "stopped" and "wall-time cap" in res.message
    assert 0 < res.t_reached < sc.duration and res.t.size > 1


def test_software_in_the_loop_c_double_equals_casadi_and_float_stays_close(model, repo):
    controller = build_controller(model, load_config())  # what generated/c was exported from
    sc = load_scenario("example1").replace(duration=3.0)
    ref = simulate_sampled(model, controller, sc)
    c_double = simulate_sil(model, controller, sc, repo / "generated" / "c", "double")
    assert np.abs(c_double.x - ref.x).max() <= 1e-9
    c_float = simulate_sil(model, controller, sc, repo / "generated" / "c", "float")
    assert c_float.status == "finished"
    # Stated bound for float32 in the loop: 1 mm (the smooth default; measured 0.33 mm over 40 s).
    assert np.abs(c_float.x[:2] - ref.x[:2]).max() <= 1e-3


def test_simulate_cli_writes_summary_timeseries_and_figures(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["simulate", "--scenario", "example1", "--duration", "2", "--tau-max", "30", "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    # 2 s is the transient: the robot is still catching up at the wheel-speed bound, so the run
    # ran and did not track (exit 3), and its one line on stderr says why.
    assert code == EXIT_NOT_TRACKING and summary["status"] == "wheel_speed_bound" and summary["tracking_bound"] == [0.025, 0.013]
    assert capsys.readouterr().err.strip().splitlines()[-1].startswith("wmr-codegen: example1 did not track (wheel_speed_bound)")
    for key in ("steady_state_max_abs_e", "rms_e", "peak_tau", "max_abs_tau", "saturated_fraction", "zeta1_min",
                "zeta1_crossed_zero", "final_Gamma_hat", "final_gamma_hat", "final_W_hat_fro", "wall_s", "realtime_factor",
                "steady_state_peak_abs_tau", "steady_state_saturated_fraction", "tau_variation", "gain_drift",
                "clipped_fraction", "clipped_sign_changes_per_s"):
        assert key in summary
    assert summary["controller_impl"] == "casadi"
    assert summary["max_abs_tau"] <= 30.0 and 0 <= summary["saturated_fraction"] <= 1
    lines = (out / "timeseries.csv").read_text().splitlines()
    assert lines[0].startswith("t,x_M,y_M") and len(lines) == 1 + 2000  # every sample by default
    assert {"trajectory.png", "errors.png", "torques.png"} <= {p.name for p in out.iterdir()}


def test_simulate_rejects_a_bad_scenario_with_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "s.toml"
    bad.write_text((data_path("scenarios/example1.toml")).read_text().replace("duration = 40.0", "duration = -1"))
    assert main(["simulate", "--scenario", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "s.toml" in err and "'duration'" in err and "positive" in err
    assert not (tmp_path / "o").exists()


def test_reproduce_writes_runs_and_a_report(tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out)]) == 0
    runs = json.loads((out / "runs.json").read_text())
    assert {(r["example"], r["controller"]) for r in runs} >= {("example1", "proposed"), ("example1", "world"), ("example2", "linear")}
    assert any(r["variant"] == "as-printed" for r in runs) and any(r["variant"] == "no-boundary-layers" for r in runs)
    for r in runs:
        assert (out / r["dir"] / "summary.json").is_file()
    assert any(r["variant"] == "smooth" and r["impl"] == "c-float" for r in runs)
    report = (out / "report.md").read_text()
    assert "Paper vs measured" in report and "[0.025, 0.013]" in report
    assert "## Chattering and saturation" in report and "chattering-zoom.png" in report
    assert "| **no** |" not in report  # the smooth configuration meets every bound, in both examples
    # Each run judged as simulate judges one: the printed configuration does not track Example 1 to the
    # paper's figure, and the report and stderr say so; reproduce ran what it was asked, so it exits 0.
    status = {r["dir"]: json.loads((out / r["dir"] / "summary.json").read_text())["status"] for r in runs}
    assert status["example1-proposed-as-printed"] != "ok"
    assert status["example1-proposed-smooth"] == status["example2-proposed-smooth"] == "ok"
    assert status["example1-proposed-smooth-lab"] == status["example2-proposed-smooth-lab"] == "ok"
    assert "## Does each run track?" in report and "The paper's printed configuration does not track Example 1" in report
    assert f"| example1-proposed-as-printed | **{status['example1-proposed-as-printed']}** |" in report
    missed = [d for d, st in status.items() if st != "ok"]
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith(f"wmr-codegen: reproduce: {len(missed)} of {len(runs)} runs do not track: ") and all(d in err for d in missed)
    for line in report.splitlines():
        if line.startswith("![") :
            assert (out / line.split("(")[1].rstrip(")")).is_file()
