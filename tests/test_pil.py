"""Processor in the loop: the float32 controller on QEMU's Cortex-M4F equals the host float build.

Skips, with the reason, where the cross toolchain or QEMU is missing (CI installs them).
"""
from __future__ import annotations

import json
import re

import pytest

from wmr_codegen import Model
from wmr_codegen.cli import main
from wmr_codegen.controller.config import load_config
from wmr_codegen.controller.core import build_controller
from wmr_codegen.pil.toolchain import DEBIAN_PACKAGES, missing_tools
from wmr_codegen.sim.scenario import load_scenario

needs_tools = pytest.mark.skipif(
    bool(missing_tools()), reason=f"{', '.join(missing_tools())} missing (Debian packages {DEBIAN_PACKAGES})"
)
KEYS = ("max_rel_diff_vs_host_float", "max_abs_diff_vs_casadi", "instructions_per_step_mean",
        "instructions_per_step_max", "stack_bytes_measured", "stack_bytes_static", "controller_text_bytes")


@pytest.fixture(scope="module")
def pil_example2(tmp_path_factory):
    """2 s of Example 2, closed loop: plant on the host, controller on the emulated target."""
    if missing_tools():
        pytest.skip(f"{', '.join(missing_tools())} missing (Debian packages {DEBIAN_PACKAGES})")
    from wmr_codegen.pil.run import run_pil

    model = Model.load()
    ctl = build_controller(model, load_config())
    scenario = load_scenario("example2").replace(duration=2.0, steady_state_from=1.0)
    out = tmp_path_factory.mktemp("pil") / "run"
    summary = run_pil(model, ctl, scenario, out)
    return summary, out


@needs_tools
def test_pil_closed_loop_equals_host_float_sil_to_1e_4_in_torque(pil_example2):
    s, out = pil_example2
    # 2 s: the loop ran to its end (it does not track yet: its status says why)
    assert s["finished"] and s["status"] != "ok" and s["steps"] == 2000 and s["target_exit_status"] == 0
    # Normwise: max_k |tau_pil - tau_host|_inf / max(1 N m, |tau_host|_inf), closed loop.
    assert s["max_rel_diff_vs_host_float"] <= 1e-4, s["max_rel_diff_vs_host_float"]
    # Step by step on the same inputs and memory only libm differs (newlib against glibc).
    assert s["max_rel_diff_vs_host_float_same_inputs"] <= 1e-5
    assert 0 < s["max_abs_diff_vs_host_float"]  # a different libm: not the same binary by accident
    assert json.loads((out / "pil" / "summary.json").read_text()) == s
    assert (out / "report.md").read_text().startswith("# Processor in the loop")


@needs_tools
def test_pil_summary_has_the_issue_keys_and_plausible_target_figures(pil_example2):
    s, _ = pil_example2
    for key in KEYS:
        assert key in s, key
    assert s["instructions_per_systick_tick"] == pytest.approx(40.0, rel=1e-3)  # 25 MHz SysTick, 1 GHz icount
    assert 500 < s["instructions_per_step_mean"] <= s["instructions_per_step_max"] < 50_000
    assert 64 <= s["stack_bytes_static"] and 64 <= s["stack_bytes_measured"] < 4096
    assert 1000 < s["controller_text_bytes"] <= s["controller_object_text_bytes"]
    assert s["heap_symbols_in_image"] == []  # no malloc anywhere in the linked image



@needs_tools
def test_the_controller_alone_keeps_the_figures_of_decisions_9(pil_example2, tmp_path):
    """Issue 14, item 6: the controller alone keeps issue 9's goals in view (<= 2500 instructions,
    <= 8 kB of text, <= 512 B of stack at one set of flags). Measured with the S7 default: -O2
    3429 instructions over these 2 s (3328 / 3383 over 10 s of Examples 1 / 2), 512 B, 10069 B;
    -Os 7991 B of text (and 520 B of stack, 3401 / 3458 instructions, measured by a run).
    The instruction goal is met by neither flag, the text goal only at -Os, the stack only at -O2:
    the bands hold the figures where they are, deterministic on the target."""
    from wmr_codegen.pil.build import build_target, export_c

    s, _ = pil_example2
    assert s["target_opt"] == "-O2" and s["stack_bytes_measured"] <= 512 and s["goals"]["stack_bytes_measured"]["met"]
    assert 3200 <= s["instructions_per_step_mean"] <= 3650, s["instructions_per_step_mean"]
    assert 9500 <= s["controller_text_bytes"] <= 10600, s["controller_text_bytes"]
    assert s["controller_state_bytes"] == 1268  # sizeof(wmr_controller_state) in float on the M4
    model = Model.load()
    c_dir = export_c(model, build_controller(model, load_config()), tmp_path)
    small = build_target(c_dir, tmp_path / "os", opt="-Os")
    assert 7500 <= small.controller_linked_text <= 8192, small.controller_linked_text
    assert small.stack_bytes_static <= 512 and not small.heap_symbols

def test_pil_without_the_tools_is_one_line_naming_the_packages_and_exit_2(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))  # no arm-none-eabi-gcc, no qemu-system-arm
    assert main(["pil", "--duration", "1", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert re.search(r"qemu-system-arm gcc-arm-none-eabi libnewlib-arm-none-eabi", err), err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "1e9"])
def test_pil_refuses_a_bad_duration(tmp_path, capsys, value):
    assert main(["pil", "--duration", value, "--out", str(tmp_path / "out")]) == 2
    assert "--duration" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@needs_tools
def test_pil_refuses_to_replace_a_foreign_directory_before_running(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("do not lose me")
    assert main(["pil", "--duration", "0.01", "--out", str(out)]) == 2
    assert "refusing to replace it" in capsys.readouterr().err
    assert (out / "thesis.tex").read_text() == "do not lose me"


def test_a_dead_target_is_reported_not_waited_for(tmp_path):
    """A target that exits at once (here: an ELF that is not one) gives TargetError, not a hang."""
    if missing_tools():
        pytest.skip(f"{', '.join(missing_tools())} missing (Debian packages {DEBIAN_PACKAGES})")
    from wmr_codegen.pil.target import PilTarget, TargetError

    bogus = tmp_path / "bogus.elf"
    bogus.write_bytes(b"\x7fELF not really")
    with pytest.raises(TargetError, match="QEMU exited"):
        PilTarget(bogus, tmp_path / "run", 47, 9, timeout_s=20)


@needs_tools
def test_pil_summary_carries_the_target_loop_s_verdict_as_simulate_gives_it(pil_example2):
    """The status is the target loop's tracking verdict (sim.verdict), the one the host float SIL
    gives the same run: 2 s of Example 2 do not track yet, and the summary says why."""
    from wmr_codegen.sim.results import summarize
    from wmr_codegen.sim.sil import simulate_c
    from wmr_codegen.sim.verdict import STATUSES, criteria_for

    s, out = pil_example2
    from wmr_codegen.controller.robot import for_robot

    model = Model.load()
    cfg = for_robot(load_config(), model)  # as pil resolves it, on the robot's ratings
    scenario = load_scenario("example2").replace(duration=2.0, steady_state_from=1.0, tau_max=model.ratings.plant_torque_limit)
    host = simulate_c(model, build_controller(model, cfg), scenario, "c-float", compare=False)
    host.meta["c"] = model.params["c"]
    expected = summarize(host, scenario, criteria_for(scenario, cfg))
    assert s["status"] in STATUSES and s["status"] == expected["status"] != "ok"
    assert s["tracking_bound"] == [0.025, 0.013] and s["steady_state_max_abs_e"][0] > 0.025
    assert f"Status: **{s['status']}**: {s['message']}" in (out / "report.md").read_text()
