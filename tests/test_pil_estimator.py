"""The loop cut at the raw sensor frame: the C estimator and controller in SIL and on the Cortex-M4F.

controller_port(cut="raw") stops the stages at the raw frame (encoders, gyro, fix); the
executor brings the firmware. In SIL that is the exported C estimator and controller on the
host (estimator.cbuild.CFirmwarePair), in PIL the target runs both (pil_target.c with
-DWMR_PIL_RAW). Skips, with the reason, where the cross toolchain or QEMU is missing.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from wmr_codegen import Model
from wmr_codegen.controller.config import load_config
from wmr_codegen.controller.core import build_controller
from wmr_codegen.pil.toolchain import DEBIAN_PACKAGES, missing_tools
from wmr_codegen.sensors.suite import load_suite
from wmr_codegen.sim.loop.definition import LoopDefinition
from wmr_codegen.sim.scenario import load_scenario


@pytest.fixture(scope="module")
def model():
    return Model.load()


@pytest.fixture(scope="module")
def controller(model):
    return build_controller(model, load_config())


@pytest.fixture(scope="module")
def pil_lab(model, controller, tmp_path_factory):
    """Example 1 on lab sensors for 10 s (the issue's PIL row and DECISIONS section 14's command, seed 0):
    the estimator and the controller on the emulated target."""
    if missing_tools():
        pytest.skip(f"{', '.join(missing_tools())} missing (Debian packages {DEBIAN_PACKAGES})")
    from wmr_codegen.pil.run import run_pil

    scenario = load_scenario("example1").replace(duration=10.0)
    out = tmp_path_factory.mktemp("pil_raw") / "run"
    return run_pil(model, controller, scenario, out, sensors=load_suite("lab")), out


def test_the_raw_cut_stops_at_the_frame_and_needs_raw_sensors(model, controller):
    sc = load_scenario("example1")
    lab = LoopDefinition(model, controller, sc, 1000.0, sensors=load_suite("lab"), firmware="ekf")
    before, after = lab.controller_port("raw")
    assert before.size1_out(0) == 7 and before.nnz_in(1) == 3 + 3 * 7  # the frame; phi, bias and the delay line
    assert lab.controller_port("meas")[0].size1_out(0) == 5
    with pytest.raises(ValueError):
        LoopDefinition(model, controller, sc, 1000.0).controller_port("raw")
    with pytest.raises(ValueError):
        lab.controller_port("firmware")


def test_sil_with_the_c_estimator_follows_the_loop_with_the_firmware_inline(model, controller, tmp_path):
    """1 s, lab sensors, double: the C estimator + C controller behind the raw cut against the same
    firmware run inside the compiled stages (meas cut). They differ only by the stages' vector
    libm (libmvec) against the estimator's libm, so they agree to far below an encoder count."""
    from wmr_codegen.pil.run import export_firmware
    from wmr_codegen.sim.runner import simulate_sil
    from wmr_codegen.sim.sil import export_c

    lab = load_suite("lab")
    sc = load_scenario("example1").replace(duration=1.0, steady_state_from=0.5)
    c_dir = export_c(controller, model, tmp_path)
    export_firmware(model, lab, 1000.0, "ekf", tmp_path)
    raw = simulate_sil(model, controller, sc, c_dir, "double", sensors=lab, seed=2, cut="raw")
    inline = simulate_sil(model, controller, sc, c_dir, "double", sensors=lab, seed=2)
    assert raw.status == "finished" and raw.t.size == 1000 and raw.meta["cut"] == "raw"
    assert np.abs(raw.x[:2] - inline.x[:2]).max() < 1e-6
    assert np.abs(raw.meas[:3] - inline.meas[:3]).max() < 1e-6
    flt = simulate_sil(model, controller, sc, c_dir, "float", sensors=lab, seed=2, cut="raw")
    assert flt.status == "finished" and np.abs(flt.x[:2] - raw.x[:2]).max() < 1e-4


@pytest.mark.skipif(bool(missing_tools()), reason="the cross toolchain or QEMU is missing")
def test_pil_with_the_estimator_meets_the_target_goals_and_says_so(pil_lab):
    """The PIL row of the real-sensors goals: <= 8000 instructions a step (mean), stack <= 1 kB,
    text <= 24 kB. The target's figures are deterministic (-icount, one toolchain); the bands
    around DECISIONS' measurements of the delayed-horizon estimator with its rings, the slip's rate
    and the innovation gate (measured on merging; see DECISIONS) catch a regression long before it
    reaches a goal."""
    s, out = pil_lab
    # 10 s of Example 1, whose steady state starts at 20 s: the loop ran to its end, with nothing to judge
    assert s["finished"] and s["status"] == "no_steady_state" and s["steps"] == 10_000 and s["target_exit_status"] == 0
    assert (s["sensors"], s["estimator"], s["cut"]) == ("lab", "ekf", "raw")
    assert 0 < s["estimator_instructions_per_step_mean"] < s["instructions_per_step_mean"] <= 8000
    assert 5300 <= s["instructions_per_step_mean"] <= 6100, s["instructions_per_step_mean"]
    assert 2000 <= s["estimator_instructions_per_step_mean"] <= 2700, s["estimator_instructions_per_step_mean"]
    assert s["stack_bytes_measured"] <= 1024 and s["controller_text_bytes"] <= 24 * 1024
    assert s["stack_bytes_measured"] <= 576 and 19_500 <= s["controller_text_bytes"] <= 23_500, s["controller_text_bytes"]
    assert s["heap_symbols_in_image"] == []
    assert all(g["met"] for g in s["goals"].values()), s["goals"]
    assert json.loads((out / "pil" / "summary.json").read_text()) == s
    assert "estimator firmware and controller" in (out / "report.md").read_text()


@pytest.mark.skipif(bool(missing_tools()), reason="the cross toolchain or QEMU is missing")
def test_pil_trajectory_stays_within_1_mm_of_the_host_float_loop_over_10_s(pil_lab):
    """The trajectory goal of the issue's PIL row. Measured 0.086 mm (DECISIONS section 14): the
    loops part at the last bit (newlib's libm against glibc's) and the gap grows until the wheel
    angles differ by a fraction of an encoder count (4.5 s), then stays there; the float
    host loop is as far from the double one (0.14 mm)."""
    s, _ = pil_lab
    assert s["max_abs_position_diff_vs_host_float"] <= 1e-3, s["max_abs_position_diff_vs_host_float"]
    assert s["max_abs_position_diff_vs_host_float"] <= 2e-4  # half an encoder count at the rim is 1.2e-4 m
    assert s["max_abs_position_diff_vs_casadi"] <= 1e-3
    assert s["goals"]["max_abs_position_diff_vs_host_float"]["met"]


@pytest.mark.skipif(bool(missing_tools()), reason="the cross toolchain or QEMU is missing")
def test_pil_estimator_equals_the_host_float_build_on_the_same_frames(pil_lab):
    """Sample by sample on the frames the target saw, only libm differs (newlib against glibc):
    a few ULP of position, over all 10 s."""
    s, _ = pil_lab
    assert s["max_abs_meas_position_diff_vs_host_float_same_frames"] <= 1e-5
    assert s["max_abs_meas_heading_diff_vs_host_float_same_frames"] <= 1e-6
    # The controller on the target's inputs and memory: 1-ULP libm differences through the laws.
    assert s["max_abs_diff_vs_host_float_same_inputs"] <= 1e-4


@pytest.mark.slow
@pytest.mark.skipif(bool(missing_tools()), reason="the cross toolchain or QEMU is missing")
def test_pil_keeps_4_fixes_in_flight_bounded_and_reports_the_estimate_error(model, controller, tmp_path):
    """Lab suite with a 20 ms latency (4 fixes in flight), 2 s on the target: before the
    delayed-horizon estimator this diverged (8.6 km of RMS error) and PIL did not show it."""
    import dataclasses

    from wmr_codegen.pil.run import run_pil

    suite = dataclasses.replace(load_suite("lab"), fix_latency=0.02)
    scenario = load_scenario("example1").replace(duration=2.0, steady_state_from=1.0)
    s = run_pil(model, controller, scenario, tmp_path / "run", sensors=suite)
    assert s["status"] != "estimator_diverged" and s["steps"] == 2000  # 2 s of Example 1: still in its transient
    assert s["estimator_rms_position_error"] < 2e-3 and s["estimator_rms_heading_error"] < 2e-3, s
    assert "steady-state RMS" in (tmp_path / "run" / "report.md").read_text()


@pytest.mark.skipif(bool(missing_tools()), reason="the cross toolchain or QEMU is missing")
def test_pil_on_the_lab_suite_at_20_ms_latency_does_not_end_ok(tmp_path):
    """The 20 ms fix latency that sent the EKF thousands of metres off: on the target too, the run is
    not ok (exit 3, one line on stderr), and the summary says whether the estimate is to blame."""
    import json
    from pathlib import Path

    from _badinput import cli

    suite = tmp_path / "lab20ms.toml"
    lab = Path(__file__).resolve().parents[1] / "wmr_codegen/data/sensors/lab.toml"
    suite.write_text(lab.read_text().replace("latency = 0.007 ", "latency = 0.02  "))
    code, _, err = cli("pil", "--sensors", str(suite), "--duration", "2", "--out", str(tmp_path / "run"))
    s = json.loads((tmp_path / "run" / "pil" / "summary.json").read_text())
    assert code == 3 and s["status"] != "ok", s["message"]
    assert err.strip().splitlines()[-1] == f"wmr-codegen: pil example1 did not track ({s['status']}): {s['message']}"
    if not s["estimator_rms_position_error"] <= s["estimator_bound"]:  # today's EKF
        assert s["status"] == "estimator_diverged"
