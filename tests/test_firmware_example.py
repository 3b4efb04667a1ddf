"""The firmware example c/main.c: the robot's estimator and controller in a closed loop on its
generated plant, with lab sensors, judged PASS or FAIL; built with the generated Makefile.

Each robot's folder is built once per module; a full run (40 s at 1 kHz) takes a fraction of a
second in C, so the default tests run it whole. The comparison with `simulate` is marked slow.
"""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from wmr_codegen.params import default_params_path, load_params

pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("cc") is None,
                                reason="make and a C compiler are needed")
HAS_ARM = shutil.which("arm-none-eabi-gcc") is not None
# The 25 kg robot of docs/DECISIONS.md, section 16: Table 1 with these keys changed.
ROBOT_25 = {"m_c": 21.0, "I_c": 1.2, "a": 0.05, "c": 0.3, "I_w": 0.0064, "I_D": 0.0032, "b": 0.225, "r": 0.08,
            "top_speed": 38.0, "torque_limit": 30.0}
FIGURE_RE = re.compile(r"^  (\S+)\s+(\S+)\s+<= (\S+)\s.*\b(ok|MISSED)$", re.M)
ROBOT_RE = re.compile(r"^robot \(wmr_plant_default_params\):(.*); rated top speed (\S+) rad/s, torque limit (\S+) N m$", re.M)


def build(src: Path, work: Path) -> Path:
    shutil.copytree(src, work)
    proc = subprocess.run(["make", "-s"], cwd=work, capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    return work


def run(exe: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=60)


def figures(stdout: str) -> dict[str, tuple[float, float, str]]:
    """{name: (value, bound, ok|MISSED)} of the judged lines."""
    return {m.group(1): (float(m.group(2)), float(m.group(3)), m.group(4)) for m in FIGURE_RE.finditer(stdout)}


def speed_bound_fraction(stdout: str) -> float:
    """The share of the steady state with a wheel's command held at the bound WMR_V_MAX (not judged)."""
    m = re.search(r"^  steady_state_speed_bound_fraction\s+(\S+)", stdout, re.M)
    assert m, stdout
    return float(m.group(1))


def robot_line(stdout: str) -> tuple[dict[str, float], float, float]:
    m = ROBOT_RE.search(stdout)
    assert m, stdout
    words = m.group(1).split()
    return {k: float(v) for k, v in zip(words[::2], words[1::2], strict=True)}, float(m.group(2)), float(m.group(3))


@pytest.fixture(scope="module")
def table1(repo, tmp_path_factory) -> Path:
    """The checked-in generated/c (Table 1), built."""
    return build(repo / "generated" / "c", tmp_path_factory.mktemp("table1") / "c")


@pytest.fixture(scope="module")
def robot25(derived, tmp_path_factory) -> Path:
    """What `generate --params robot25.toml` writes (the session's derivation reused), built."""
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.generate import render_all, write_rendered
    from wmr_codegen.params import load_ratings, load_unmodeled

    d = tmp_path_factory.mktemp("robot25")
    text = default_params_path().read_text()
    for key, value in ROBOT_25.items():
        text, n = re.subn(rf"^{key} = \S+", f"{key} = {value!r}", text, flags=re.M)
        assert n == 1, key
    table = d / "robot25.toml"
    table.write_text(text)
    rendered = render_all(load_params(table), load_config(), str(table), load_unmodeled(table), load_ratings(table), derived=derived)
    write_rendered(rendered, d / "gen")
    return build(d / "gen" / "c", d / "c")


def assert_passes(stdout: str, returncode: int) -> dict:
    figs = figures(stdout)
    assert len(figs) == 8, stdout
    for name, (value, bound, verdict) in figs.items():
        assert verdict == "ok" and value <= bound, (name, stdout)
    assert stdout.rstrip().endswith("\nPASS") and returncode == 0, stdout
    return figs


@pytest.mark.parametrize("exe, precision", [("example", "double"), ("example_float", "float32")])
def test_table1_example_passes_the_lab_row(table1, exe, precision):
    proc = run(table1 / exe)
    assert f"on example1, lab sensors, {precision}: 40 s at 1000 Hz, seed 1" in proc.stdout
    assert_passes(proc.stdout, proc.returncode)
    params, top, limit = robot_line(proc.stdout)
    assert params == pytest.approx(load_params(), rel=1e-5) and (top, limit) == (20.0, 30.0)
    assert speed_bound_fraction(proc.stdout) == 0.0


def test_a_run_that_misses_a_bound_says_fail_and_exits_1(table1):
    """2 s: the steady state's window (from 1 s) is still the transient of (33), the robot 4 m
    behind its target at the wheel-speed bound, and the output says so."""
    proc = run(table1 / "example", "2")
    assert proc.returncode == 1 and proc.stdout.rstrip().endswith("\nFAIL"), proc.stdout
    assert figures(proc.stdout)["steady_state_max_abs_e[0]"][2] == "MISSED"
    assert "steady state, t >= 1 s (1000 samples)" in proc.stdout
    assert speed_bound_fraction(proc.stdout) == 1.0


@pytest.mark.parametrize("args", [["0"], ["-1"], ["nan"], ["2s"], ["1", "x"], ["1", "2", "3"]])
def test_bad_arguments_exit_2_with_the_usage(table1, args):
    proc = run(table1 / "example", *args)
    assert proc.returncode == 2 and "usage:" in proc.stderr and proc.stdout == ""


def test_a_seed_repeats_its_run_and_another_seed_draws_another(table1):
    one, again, other = (run(table1 / "example", "1", s).stdout for s in ("7", "7", "8"))
    assert one == again
    assert figures(one)["estimator_rms_position_error"] != figures(other)["estimator_rms_position_error"]


def test_make_run_runs_both_precisions(table1):
    proc = subprocess.run(["make", "-s", "run"], cwd=table1, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.count("\nPASS\n") == 2, proc.stdout + proc.stderr


def test_no_number_of_table_1_is_typed_in_the_template():
    """The old example hard-coded inertia = 1.3, r/2 = 0.075 and r/(2b) = 0.25: every robot number
    now comes from the generated headers (the scenario, sensors and bounds are rendered in)."""
    from wmr_codegen.cexport import template_text

    code = re.sub(r"/\*.*?\*/", "", template_text("main.c"), flags=re.S)
    literals = {float(x) for x in re.findall(r"(?<![\w.$])(\d+\.\d*(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)", code)}
    table1 = set(load_params().values()) | {1.3, 0.075, 0.25, 20.0, 30.0, 15.0}
    # 0.5 (rounding the sample count) and 2.0 (Box-Muller, 2 pi) are arithmetic, not c or m_w.
    assert literals & table1 <= {0.5, 2.0}, sorted(literals & table1)


def test_another_robot_gets_its_own_example_and_it_passes(robot25, table1):
    mine, paper = (d / "main.c" for d in (robot25, table1))
    differ = [(a, b) for a, b in zip(mine.read_text().splitlines(), paper.read_text().splitlines(), strict=True) if a != b]
    # every robot number is in its headers: the files differ in the inputs' hash, nothing else
    assert len(differ) == 1 and "SHA-256" in differ[0][0], differ
    for exe in ("example", "example_float"):
        proc = run(robot25 / exe)
        figs = assert_passes(proc.stdout, proc.returncode)
        params, top, limit = robot_line(proc.stdout)
        assert {k: params[k] for k in ROBOT_25 if k in params} == pytest.approx({k: v for k, v in ROBOT_25.items() if k in params})
        assert (top, limit) == (38.0, 30.0)
        # its own figures: the light robot needs a third of Table 1's torque (DECISIONS 16)
        paper_figs = figures(run(table1 / exe).stdout)
        assert max(figs[f"steady_state_peak_abs_tau[{i}]"][0] for i in (0, 1)) < 0.5 * min(
            paper_figs[f"steady_state_peak_abs_tau[{i}]"][0] for i in (0, 1))


@pytest.mark.skipif(not HAS_ARM, reason="arm-none-eabi-gcc is not installed (Debian package gcc-arm-none-eabi)")
@pytest.mark.parametrize("robot", ["table1", "robot25"])
def test_make_arm_cross_compiles_the_firmware_and_the_example(robot, request):
    work = request.getfixturevalue(robot)
    proc = subprocess.run(["make", "-s", "arm"], cwd=work, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    totals = re.findall(r"^\s*(\d+)\s+(\d+)\s+(\d+)\s+\d+\s+\w+\s+\(TOTALS\)", proc.stdout, re.M)
    assert len(totals) == 2, proc.stdout  # the firmware, then the example
    for name in ("arm_wmr_controller.o", "arm_wmr_est_float.o", "arm_main.o", "arm_wmr_plant_float.o"):
        assert name in proc.stdout


def test_generate_scenario_example2_runs_the_curve_and_passes(repo, table1, tmp_path):
    from wmr_codegen.firmware_example import example_banner_lines, main_source
    from wmr_codegen.generate import tool_versions
    from wmr_codegen.model import Model
    from wmr_codegen.sim.plant import parametric_functions

    _, keys = parametric_functions(Model.load())
    work = tmp_path / "c"
    shutil.copytree(repo / "generated" / "c", work)
    (work / "main.c").write_text(main_source(keys, example_banner_lines(tool_versions(), "test", "example2"), "example2"))
    assert "{2.0, 0.1, -3.0, 0.0, 0.2}, /* x_D */" in (work / "main.c").read_text()  # (34)
    assert subprocess.run(["make", "-s", "example"], cwd=work, capture_output=True).returncode == 0
    proc = run(work / "example")
    assert "on example2, lab sensors" in proc.stdout
    assert_passes(proc.stdout, proc.returncode)


def test_generate_refuses_a_bad_scenario_by_name_before_deriving(tmp_path, capsys):
    from wmr_codegen.cli import main

    missing = tmp_path / "nope.toml"
    assert main(["generate", "--scenario", str(missing), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert str(missing) in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_figures_agree_with_simulate_c_float_statistically(table1, tmp_path):
    """The example in float32 and `simulate --sensors lab --controller-impl c-float` run the same
    firmware on the same scenario but draw their sensors' noise from other generators, so their
    figures are compared as samples: 16 seeds of the C example against 3 of simulate, each figure's
    means within 4 standard errors, se = sd_C sqrt(1/16 + 1/3) (sd_C: the example's spread over its
    seeds). That detects a bias of about 2 % in max |e|, 3 % in the torque variation and the
    estimator's RMS, 25 % in the (noisy, extreme-valued) peak torque; never at the limit in either."""
    import json

    from wmr_codegen.cli import main

    names = ["steady_state_max_abs_e[0]", "steady_state_max_abs_e[1]", "steady_state_peak_abs_tau[0]",
             "steady_state_peak_abs_tau[1]", "tau_variation[0]", "tau_variation[1]", "estimator_rms_position_error"]
    c = np.array([[figures(run(table1 / "example_float", "40", str(s)).stdout)[n][0] for n in names] for s in range(1, 17)])
    sims = []
    for seed in (1, 2, 3):
        out = tmp_path / f"sim{seed}"
        assert main(["simulate", "--scenario", "example1", "--sensors", "lab", "--controller-impl", "c-float", "--seed", str(seed),
                     "--no-plots", "--every", "10000", "--out", str(out)]) == 0
        s = json.loads((out / "summary.json").read_text())
        assert s["steady_state_saturated_fraction"] == 0.0
        sims.append([*s["steady_state_max_abs_e"], *s["steady_state_peak_abs_tau"], *s["tau_variation"],
                     s["estimator_rms_position_error"]])
    sim = np.array(sims)
    se = c.std(axis=0, ddof=1) * np.sqrt(1 / len(c) + 1 / len(sim))
    z = np.abs(sim.mean(axis=0) - c.mean(axis=0)) / se
    assert np.all(z <= 4.0), dict(zip(names, np.round(z, 2)))
