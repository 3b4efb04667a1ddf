"""Seeds, output directories, M's checks, the wheel-speed bound and keys defined twice, outside the
sweep code. Each test fails on the code before its fix (commit e62118f): a traceback, an exit 0, a lost file or a line that names the wrong key."""
from __future__ import annotations

import itertools
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from _badinput import TABLE1, cli, one_error_line, params_file, tree
from wmr_codegen.cli.common import EXIT_NOT_TRACKING

REPO = Path(__file__).resolve().parents[1]
EXAMPLE1 = (REPO / "wmr_codegen/data/scenarios/example1.toml").read_text()


# Seeds ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("args", [["--noise=0.1,0,0", "--seed", "-1"], ["--seed", "-1"], ["--seed", str(2**64)]])
def test_a_negative_or_too_large_seed_is_one_line_with_or_without_noise(tmp_path, args):
    code, _, err = cli("simulate", *args, "--duration", "0.01", "--no-plots", "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and "key '--seed'" in line and "2**64 - 1" in line, line
    assert not (tmp_path / "run").exists()


def test_seed_option_takes_whole_numbers_only():
    from wmr_codegen.errors import InputError
    from wmr_codegen.sim.limits import MAX_SEED, seed_option

    assert seed_option(np.int64(7), "f", "seed") == 7 and seed_option(MAX_SEED, "f", "seed") == MAX_SEED
    assert seed_option(None, "f", "seed") is None
    for bad in (-1, MAX_SEED + 1, True, 2.0, "3"):
        with pytest.raises(InputError, match="key 'seed'"):
            seed_option(bad, "f", "seed")


# A file the user added to an output directory -----------------------------------------------------

def test_generate_refuses_to_replace_a_directory_holding_a_file_its_manifest_does_not_list(tmp_path):
    out = tmp_path / "gen"
    assert cli("generate", "--out", str(out), "--quiet")[0] == 0
    (out / "notes.txt").write_text("my notes\n")
    before = tree(out)
    code, _, err = cli("generate", "--out", str(out), "--quiet")
    line = one_error_line(err)
    assert code == 2 and "notes.txt" in line and "does not list" in line, line
    assert tree(out) == before


def test_simulate_lists_its_files_and_keeps_a_file_the_user_added(tmp_path):
    out = tmp_path / "run"
    args = ("simulate", "--duration", "0.01", "--no-plots", "--out", str(out))
    assert cli(*args)[0] == EXIT_NOT_TRACKING  # 10 ms do not track; the output is written all the same
    listed = json.loads((out / "manifest.json").read_text())["files"]
    assert sorted(listed) == sorted(p.name for p in out.iterdir() if p.name != "manifest.json")
    assert cli(*args)[0] == EXIT_NOT_TRACKING  # only its own files: replaced
    (out / "sub").mkdir()
    (out / "sub" / "notes.txt").write_text("mine\n")
    before = tree(out)
    code, _, err = cli(*args)
    assert code == 2 and "sub/notes.txt" in one_error_line(err)
    assert tree(out) == before


def test_pycache_beside_generated_init_does_not_block_a_regeneration(tmp_path):
    from wmr_codegen.fsutil import GENERATE_KIND, check_output_dir
    from wmr_codegen.model import packaged_generated_dir

    d = tmp_path / "gen"
    shutil.copytree(packaged_generated_dir(), d, ignore=shutil.ignore_patterns("__pycache__"))
    (d / "__pycache__").mkdir()
    (d / "__pycache__" / "__init__.cpython-311.pyc").write_bytes(b"\0")
    assert check_output_dir(d, GENERATE_KIND) == d


# simulate --params with a singular M ------------------------------------------------------------------

def test_simulate_params_runs_the_M_checks_of_generate_and_names_the_same_key(tmp_path):
    f = params_file(tmp_path, I_c="1e12", b="1e-6")  # M has an eigenvalue of 0 in double
    code, _, err = cli("simulate", "--params", str(f), "--duration", "0.01", "--no-plots", "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and str(f) in line and "M of (5)" in line, line
    gen_code, _, gen_err = cli("generate", "--params", str(f), "--out", str(tmp_path / "gen"))
    gen_line = one_error_line(gen_err)
    assert gen_code == 2 and "key 'I_c'" in gen_line and "key 'I_c'" in line
    assert not (tmp_path / "run").exists() and not (tmp_path / "gen").exists()


# A target faster than the robot -------------------------------------------------------------------------

def fast_scenario(tmp_path: Path, rate: float = 100.0) -> Path:
    sc = tmp_path / "fast.toml"
    sc.write_text(EXAMPLE1.replace("rate = 0.4", f"rate = {rate}").replace("rate = 0.3", f"rate = {rate}"))
    return sc


def test_a_target_beyond_the_wheel_speed_bound_is_refused_with_the_speeds(tmp_path):
    sc = fast_scenario(tmp_path)
    code, _, err = cli("simulate", "--scenario", str(sc), "--duration", "1", "--no-plots", "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and str(sc) in line and "key 'target'" in line and "141 m/s" in line and "3.75 m/s" in line, line
    assert not (tmp_path / "run").exists()


def test_a_target_within_the_bound_or_a_controller_without_one_runs(tmp_path):
    ok = fast_scenario(tmp_path, rate=2.6)  # 3.68 m/s, under 3.75: the target's speed alone passes ...
    code, _, err = cli("simulate", "--scenario", str(ok), "--duration", "0.01", "--no-plots", "--out", str(tmp_path / "a"))
    line = one_error_line(err)
    # ... but not the feasibility under the slips (31), which names the wheel speed it needs and the bound
    assert code == 2 and "key 'target'" in line and "rad/s of a wheel" in line and "guard.v_max" in line, line
    code, _, err = cli("simulate", "--scenario", str(ok), "--duration", "0.01", "--no-plots", "--allow-infeasible",
                       "--out", str(tmp_path / "a"))
    assert code == EXIT_NOT_TRACKING and "did not track (infeasible)" in err, err
    paper = str(REPO / "wmr_codegen/data/controller_paper.toml")  # v_max = 0: no bound to compare with
    code, _, err = cli("simulate", "--scenario", str(fast_scenario(tmp_path)), "--config", paper, "--duration", "0.01",
                       "--tau-max", "0", "--no-plots", "--out", str(tmp_path / "b"))  # nor a torque limit
    assert code == EXIT_NOT_TRACKING and "error" not in err, err


def test_top_speed_is_the_largest_speed_of_the_tracked_point_over_the_wheel_box():
    from wmr_codegen.params import load_params
    from wmr_codegen.sim.scenario import top_speed

    for p in (load_params(), {**load_params(), "c": 0.1}):
        r, b, c, v_max = p["r"], p["b"], p["c"], 15.0
        u = np.linspace(-v_max, v_max, 61)
        best = max(np.hypot(r * (ur + ul) / 2, c * r * (ur - ul) / (2 * b)) for ur, ul in itertools.product(u, u))
        assert top_speed(p, v_max) == pytest.approx(best, rel=1e-12)


# The option a bad sample count is blamed on ------------------------------------------------------------

@pytest.mark.parametrize(
    "args, key",
    [
        (["--rate", "1e-9", "--duration", "40"], "--rate"),
        (["--rate", "1e12", "--duration", "40"], "--rate"),
        (["--rate", "1e-9", "--duration", "1"], "--rate"),
        (["--rate", "1000", "--duration", "1e9"], "--duration"),
        (["--rate", "1", "--duration", "1e-4"], "--duration"),
        (["--rate", "1", "--duration", "0.5"], "--duration"),  # neither alone: the duration, as before
    ],
)
def test_the_option_named_is_the_one_that_alone_is_out_of_range(tmp_path, args, key):
    code, _, err = cli("simulate", *args, "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and f"key '{key}'" in line, line


# Conflicting TOML keys name the key ------------------------------------------------------------------

@pytest.mark.parametrize(
    "option, text, key",
    [
        ("--params", TABLE1 + "m_c = 31.0\n", "m_c"),
        ("--params", TABLE1 + "r.x = 1\n", "r.x"),
        ("--config", "[rbf]\nhidden = 20\nseed = 1\nhidden = 21\n", "rbf.hidden"),
        ("--config", "[rbf]\nhidden = 20\n[guard]\nmu = 0.1\n[rbf]\nseed = 3\n", "rbf"),
        ("--config", '[rbf]\n"odd.key" = 1\n"odd.key" = 2\n', 'rbf."odd.key"'),
        ("--scenario", EXAMPLE1 + "[target.x]\noffset = 1.0\n", "target.x"),
        ("--scenario", EXAMPLE1.replace("initial_wheel_speeds = [0.0, 0.0]", "initial_wheel_speeds = [\n  0.0,\n  0.0]\n"
                                        "initial_wheel_speeds = [\n  1.0,\n  0.0]"), "initial_wheel_speeds"),
        ("--scenario", EXAMPLE1 + "[plant]\ntau_max = 1.0\n", "plant"),
    ],
)
def test_a_key_defined_twice_is_named(tmp_path, option, text, key):
    f = tmp_path / "in.toml"
    f.write_text(text)
    code, _, err = cli("simulate", option, str(f), "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and str(f) in line and f"key '{key}'" in line and "conflicts with an earlier definition" in line, line


def test_a_key_defined_twice_in_a_sweep_spec_names_the_table_of_the_array(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('scenario = "example1"\nruns = 2\n[[controller]]\nname = "a"\n[[controller]]\nname = "b"\nname = "c"\n')
    code, _, err = cli("sweep", "--spec", str(spec), "--out", str(tmp_path / "sw"))
    line = one_error_line(err)
    assert code == 2 and "key 'controller[1].name'" in line, line
