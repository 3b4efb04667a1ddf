"""Issue 10: one regression test per class of bad input. Each ends in one line and exit 2
(or, for the cleanup classes, in nothing left behind), and nothing already written is lost."""
from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np
import pytest

# Only names that existed before the fix are imported here, so that this file also runs
# (and fails, class by class) against the code before it.
from wmr_codegen.cli import main
from wmr_codegen.controller.config import load_config
from wmr_codegen.errors import InputError
from wmr_codegen.params import PARAMETER_KEYS, default_params_path, load_params
from wmr_codegen.tomlio import read_toml

TABLE1 = default_params_path().read_text()
MAX_HIDDEN = 1000  # wmr_codegen.controller.config.MAX_HIDDEN, checked below
MAX_TOML_BYTES = 1 << 20  # wmr_codegen.tomlio.MAX_TOML_BYTES, checked below
# "wmr-codegen: error: " + file (240) + ": key '" + key (120) + "': " + reason (300)
MAX_LINE = 700


def cli(*args: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:  # argparse --help and its own errors
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def one_error_line(err: str) -> str:
    """The stderr of a refused command: exactly one line, ours, no traceback, not absurdly long."""
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1, err
    assert lines[0].startswith("wmr-codegen: error: "), err
    assert "Traceback" not in err and len(lines[0]) <= MAX_LINE, err
    return lines[0]


def tree(d: Path) -> dict[str, str]:
    """Every entry below d (hidden ones too), with the hash of each file."""
    out = {}
    for p in sorted(d.rglob("*")):
        rel = p.relative_to(d).as_posix()
        out[rel] = "link:" + os.readlink(p) if p.is_symlink() else (hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir")
    return out


def params_file(tmp_path: Path, **changes: str) -> Path:
    text = TABLE1
    for key, value in changes.items():
        lines = [f"{key} = {value}" if ln.split("=")[0].strip() == key else ln for ln in text.splitlines()]
        text = "\n".join(lines) + "\n"
    f = tmp_path / "params.toml"
    f.write_text(text)
    return f


def textbook_M(p) -> np.ndarray:
    """M of (5) in closed form (tests/test_derivation.py checks it equals the derivation)."""
    m = p["m_c"] + 2 * p["m_w"]
    inertia = p["I_c"] + p["m_c"] * p["a"] ** 2 + 2 * p["m_w"] * p["b"] ** 2 + 2 * p["I_D"]
    r2, b2 = p["r"] ** 2, p["b"] ** 2
    m11 = r2 * (m * b2 + inertia) / (4 * b2) + p["I_w"]
    m12 = r2 * (m * b2 - inertia) / (4 * b2)
    return np.array([[m11, m12], [m12, m11]])


def textbook_M_float(p) -> np.ndarray:
    with np.errstate(all="ignore"):
        return textbook_M({k: np.float64(v) for k, v in p.items()})


# 1. Sample count ----------------------------------------------------------------

@pytest.mark.parametrize(
    "args, key",
    [
        (["--rate", "inf"], "--rate"),
        (["--rate", "nan"], "--rate"),
        (["--duration", "inf"], "--duration"),
        (["--duration", "1e308"], "--duration"),
        (["--duration", "1e-4"], "--duration"),
        (["--rate", "1", "--duration", "0.5"], "--duration"),
        (["--rate", "1e-9"], "--rate"),
        (["--rate", "1e-9", "--controller-impl", "c"], "--rate"),
        (["--duration", "1e9"], "--duration"),
        (["--rate", "1e9"], "--rate"),
        (["--duration", "-1"], "--duration"),
        (["--mode", "continuous", "--duration", "1e9"], "--duration"),
    ],
)
def test_1_sample_count_is_refused_up_front_naming_the_option(tmp_path, args, key):
    out = tmp_path / "run"
    code, _, err = cli("simulate", *args, "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and f"key '{key}'" in line and "command line" in line, line
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_1_scenario_duration_1e308_names_the_scenario_file_and_key(tmp_path):
    sc = tmp_path / "long.toml"
    sc.write_text(
        (Path(__file__).resolve().parents[1] / "wmr_codegen/data/scenarios/example1.toml").read_text()
        .replace("duration = 40.0", "duration = 1e308")
    )
    assert "1e308" in sc.read_text()
    code, _, err = cli("simulate", "--scenario", str(sc), "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and str(sc) in line and "key 'duration'" in line and "limit" in line


def test_1_memory_estimate_against_the_budget(tmp_path, monkeypatch):
    """hidden = 1000 for 1000 s at 1 kHz is about 50 GB: refused against a 1 GiB budget."""
    from wmr_codegen.sim import limits

    cfg = tmp_path / "big.toml"
    cfg.write_text(f"[rbf]\nhidden = {MAX_HIDDEN}\n")
    monkeypatch.setattr(limits, "memory_budget", lambda: 1 << 30)
    code, _, err = cli("simulate", "--config", str(cfg), "--duration", "1000", "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and "key '--duration'" in line and "GiB" in line
    with pytest.raises(InputError, match="GiB"):
        limits.check_memory(10**6, 1001, 2007, 9, limits.Source("f", "duration"), budget=1 << 30)
    assert limits.check_memory(40_000, 21, 47, 9, limits.Source("f", "duration"), budget=1 << 30) < 1 << 30


# 2. Network size ------------------------------------------------------------------

@pytest.mark.parametrize("hidden", ["1000000000", "100000", str(MAX_HIDDEN + 1), "0", "-3", "2.5", "true", '"20"'])
def test_2_rbf_hidden_is_bounded_and_the_bound_is_in_the_error(tmp_path, hidden):
    from wmr_codegen.controller import config

    assert config.MAX_HIDDEN == MAX_HIDDEN
    cfg = tmp_path / "net.toml"
    cfg.write_text(f"[rbf]\nhidden = {hidden}\n")
    code, _, err = cli("generate", "--config", str(cfg), "--out", str(tmp_path / "gen"))
    line = one_error_line(err)
    assert code == 2 and "key 'rbf.hidden'" in line
    if hidden.lstrip("-").isdigit() and int(hidden) > 1:
        assert str(MAX_HIDDEN) in line
    assert not (tmp_path / "gen").exists()


# 3. --tau-max nan -------------------------------------------------------------------

@pytest.mark.parametrize("extra", [[], ["--controller-impl", "c"], ["--mode", "continuous"]])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "-1"])
def test_3_tau_max_must_be_a_finite_non_negative_number(tmp_path, value, extra):
    code, _, err = cli("simulate", "--tau-max", value, *extra, "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and "key '--tau-max'" in line
    assert not (tmp_path / "run").exists()


# 4. Scenario plant --------------------------------------------------------------------

@pytest.mark.parametrize("plant", ["5", "true", "[1, 2]", '"s"', "1979-05-27"])
def test_4_scenario_plant_that_is_not_a_table(tmp_path, plant):
    sc = tmp_path / "sc.toml"
    sc.write_text(f"duration = 1\ninitial_pose = [0, 0, 0]\nslip = {{}}\nplant = {plant}\n[target.x]\noffset = 1\n[target.y]\n")
    code, _, err = cli("simulate", "--scenario", str(sc), "--out", str(tmp_path / "run"))
    line = one_error_line(err)
    assert code == 2 and "key 'plant'" in line and "must be a table" in line, line
    assert "plant.s" not in line


# 5. Overflow in the parameters ----------------------------------------------------------

@pytest.mark.parametrize(
    "key, value", [("b", "1e-200"), ("r", "1e200"), ("I_c", "1e30"), ("m_w", "1e-300"), ("a", "-1e13"), ("c", "1" + "0" * 400)]
)
def test_5_parameter_magnitudes_outside_the_box_name_the_key(tmp_path, key, value):
    f = params_file(tmp_path, **{key: value})
    code, _, err = cli("generate", "--params", str(f), "--out", str(tmp_path / "gen"))
    line = one_error_line(err)
    assert code == 2 and str(f) in line and f"key '{key}'" in line, line
    assert not (tmp_path / "gen").exists()


def test_5_check_inertia_blames_I_c_when_M_loses_an_eigenvalue_in_double():
    from wmr_codegen.params import check_inertia

    p = load_params()
    p["I_c"] = 1e30  # the case: accepted before, and M had an eigenvalue of exactly 0
    eig = np.linalg.eigvalsh(textbook_M(p))
    assert eig[0] <= 0  # what double makes of it
    with pytest.raises(InputError, match="not positive definite") as exc:
        check_inertia(p, "p.toml", textbook_M_float)
    assert exc.value.key == "I_c"


@pytest.mark.parametrize("key, value", [("b", 1e-200), ("r", 1e200), ("r", 1e160)])
def test_5_check_inertia_turns_overflow_into_an_input_error(key, value):
    from wmr_codegen.params import check_inertia

    p = {**load_params(), key: value}
    with pytest.raises(InputError) as exc:
        check_inertia(p, "p.toml", textbook_M_float)
    assert exc.value.key == key


def test_5_check_inertia_accepts_table_1_and_a_robot_of_other_size():
    from wmr_codegen.params import check_inertia

    check_inertia(load_params(), "t", textbook_M_float)
    check_inertia({**load_params(), "m_c": 3.0, "I_c": 0.1, "b": 0.05, "r": 0.02}, "t", textbook_M_float)


def test_5_generate_refuses_an_ill_conditioned_M_after_the_derivation(tmp_path, repo):
    """In range key by key, but cond(M) ~ 1e22: the derivation runs, then the check refuses."""
    f = params_file(tmp_path, I_c="1e12", b="1e-6")
    out = tmp_path / "gen"
    shutil.copytree(repo / "generated", out)
    before = tree(out)
    code, _, err = cli("generate", "--params", str(f), "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and "key 'I_c'" in line and "M of (5)" in line, line
    assert tree(out) == before and sorted(p.name for p in tmp_path.iterdir()) == ["gen", "params.toml"]


# 6. Overflow in the config -----------------------------------------------------------------

@pytest.mark.parametrize(
    "toml, key",
    [
        ("[rbf]\nwidth = 1e300\n", "rbf.width"),
        ("[rbf]\nwidth = 1e-300\n", "rbf.width"),
        ("[guard]\nmu = 1e300\n", "guard.mu"),
        ("[guard]\nmu = 1e-300\n", "guard.mu"),
        ("[rbf]\nW0_low = -1e308\nW0_high = 1e308\n", "rbf.W0_low"),
        ("[rbf]\ninput_scale = [1e-300, 1, 1, 1, 1, 1]\n", "rbf.input_scale"),
        ("[kinematic]\nLambda = [1e300, 5]\n", "kinematic.Lambda"),
        ("[dynamic]\nP = 1e300\n", "dynamic.P"),
        ("[rbf]\nseed = 1" + "0" * 100 + "\n", "rbf.seed"),
        ("[rbf]\nQ = 1" + "0" * 400 + "\n", "rbf.Q"),
    ],
)
def test_6_config_overflow_is_refused(tmp_path, toml, key):
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(toml)
    code, _, err = cli("generate", "--config", str(cfg), "--out", str(tmp_path / "gen"))
    line = one_error_line(err)
    assert code == 2 and str(cfg) in line and f"key '{key}'" in line, line
    assert not (tmp_path / "gen").exists()


def test_6_the_config_bounds_themselves_export_finite_c():
    """At every bound at once, the exported C has no INFINITY or NAN constant."""
    from wmr_codegen import Model
    from wmr_codegen.cexport import render_c
    from wmr_codegen.controller import config as C
    from wmr_codegen.controller.core import build_controller

    model = Model.load()
    for extreme in (
        dict(width=C.MIN_SCALE, mu=C.MIN_MU, input_scale=(C.MIN_SCALE,) * 6),
        dict(width=C.MAX_SCALE, mu=C.MAX_MU, input_scale=(C.MAX_SCALE,) * 6, H=C.MAX_GAIN, Q=C.MAX_GAIN,
             W0_low=-C.MAX_GAIN, W0_high=C.MAX_GAIN, Lambda=(C.MAX_GAIN,) * 2, K=(C.MAX_GAIN,) * 2),
    ):
        cfg = load_config().replace(W_max=0.0, **extreme)  # no projection ball: W0 spans the bounds
        files = render_c(build_controller(model, cfg), ["test"], "0" * 64)
        for name, data in files.items():
            if name.endswith((".c", ".h")):
                text = data.decode()
                assert not re.search(r"INFINITY|\bNAN\b|\binf\b|\bnan\b", text), name


# 7. Files that are not files ------------------------------------------------------------------

def _finishes(fn, seconds: float = 20.0):
    """Run fn in a daemon thread; fail (instead of hanging the suite) if it blocks."""
    box: dict = {}

    def target():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed back to the test
            box["error"] = exc

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), "blocked"
    return box


@pytest.mark.parametrize("kind", ["fifo", "dev_zero", "directory", "dev_null"])
def test_7_only_regular_files_are_read_and_nothing_blocks(tmp_path, kind):
    path = {"dev_zero": Path("/dev/zero"), "dev_null": Path("/dev/null"), "directory": tmp_path}.get(kind)
    if kind == "fifo":
        path = tmp_path / "fifo"
        os.mkfifo(path)
    box = _finishes(lambda: read_toml(path))
    assert isinstance(box.get("error"), InputError), box
    assert str(path) in str(box["error"])
    box = _finishes(lambda: cli("generate", "--params", str(path), "--out", str(tmp_path / "gen")))
    code, _, err = box["value"]
    assert code == 2 and str(path) in one_error_line(err)


@pytest.mark.parametrize(
    "text",
    ["a = " + "[" * 5000 + "]" * 5000, "a = " + "{b = " * 3000 + "1" + "}" * 3000, "[" + ".".join(["t"] * 40) + "]\n"],
    ids=["arrays", "inline-tables", "dotted-header"],
)
def test_7_deep_nesting_is_one_line(tmp_path, text):
    f = tmp_path / "deep.toml"
    f.write_text(text)
    code, _, err = cli("generate", "--params", str(f), "--out", str(tmp_path / "gen"))
    line = one_error_line(err)
    assert code == 2 and "nested more than" in line


def test_7_size_limit(tmp_path):
    from wmr_codegen import tomlio

    assert tomlio.MAX_TOML_BYTES == MAX_TOML_BYTES
    f = tmp_path / "big.toml"
    f.write_text(TABLE1 + "#" * (MAX_TOML_BYTES - len(TABLE1.encode()) + 1))
    assert f.stat().st_size == MAX_TOML_BYTES + 1
    code, _, err = cli("generate", "--params", str(f), "--out", str(tmp_path / "gen"))
    assert code == 2 and "larger than the limit" in one_error_line(err)
    f.write_text(TABLE1 + "#" * (MAX_TOML_BYTES - len(TABLE1.encode()) - 1))
    assert load_params(f) == load_params()


# 8. --out paths -----------------------------------------------------------------------------------

def _without_root_powers() -> list[str]:
    """A command prefix under which file permissions apply: root without CAP_DAC_OVERRIDE."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("running as root without setpriv: permissions cannot be tested")
    return [setpriv, "--bounding-set=-dac_override,-dac_read_search"]


@pytest.mark.parametrize(
    "make, fragment",
    [
        (lambda d: (d / "afile").write_text("x") and d / "afile" / "out", "is not a directory"),
        (lambda d: Path("/proc/x"), "pseudo-filesystem"),
        (lambda d: Path("/sys/x"), "pseudo-filesystem"),
        (lambda d: d / ("n" * 300), "at most"),
        (lambda d: d / ("n" * 250), "temporary sibling"),
        (lambda d: (os.symlink(d / "nowhere", d / "dangling"), d / "dangling")[1], "dangling symbolic link"),
        (lambda d: (os.symlink(d / "loop", d / "loop"), d / "loop")[1], "symbolic link"),
        (lambda d: Path("."), "current directory"),
        (lambda d: Path(".."), "current directory"),
        (lambda d: Path("/"), "current directory"),
        (lambda d: (d / "f.txt").write_text("x") and d / "f.txt", "not a directory"),
    ],
    ids=["file-as-parent", "proc", "sys", "300-chars", "250-chars", "dangling-link", "link-loop", "dot", "dotdot", "root", "a-file"],
)
@pytest.mark.parametrize("command", ["simulate", "generate"])
def test_8_out_paths_are_one_line_exit_2(tmp_path, monkeypatch, make, fragment, command):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    target = make(work)
    before = tree(tmp_path)
    args = ["simulate", "--duration", "0.01", "--no-plots"] if command == "simulate" else ["generate", "--quiet"]
    code, _, err = cli(*args, "--out", str(target))
    line = one_error_line(err)
    assert code == 2 and fragment in line, line
    assert tree(tmp_path) == before


def _run_without_root_powers(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*_without_root_powers(), sys.executable, "-m", "wmr_codegen.cli", *args],
        cwd=cwd, capture_output=True, text=True, timeout=120,
    )


def test_8_unwritable_parent_and_unreadable_existing_directory():
    """Permissions mean nothing to root, so as root the command runs without CAP_DAC_OVERRIDE."""
    base = Path(tempfile.mkdtemp(prefix="wmr-perm-", dir="/tmp"))
    try:
        os.chmod(base, 0o755)
        locked = base / "locked"
        locked.mkdir(mode=0o555)
        os.chmod(locked, 0o555)
        unreadable = base / "unreadable"
        unreadable.mkdir()
        (unreadable / "thesis.tex").write_text("precious")
        os.chmod(unreadable, 0o000)
        for out, fragment in ((locked / "out", "no write permission"), (unreadable, "cannot be read")):
            proc = _run_without_root_powers(["generate", "--quiet", "--out", str(out)], base)
            assert proc.returncode == 2, proc.stderr
            assert fragment in one_error_line(proc.stderr)
        os.chmod(unreadable, 0o700)
        assert (unreadable / "thesis.tex").read_text() == "precious"
        assert sorted(p.name for p in base.iterdir()) == ["locked", "unreadable"]
        assert list(locked.iterdir()) == []
    finally:
        for d in (base / "unreadable", base / "locked"):
            if d.exists():
                os.chmod(d, 0o700)
        shutil.rmtree(base)


# 9. A symlink to a directory ------------------------------------------------------------------------

def test_9_symlink_to_a_directory_is_followed_and_never_renamed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("real").mkdir()
    os.symlink("real", "lnk")
    for run in range(2):  # the second replaces the first output, through the link
        code, _, err = cli("simulate", "--duration", "0.01", "--no-plots", "--out", "lnk")
        assert code == 0, err
        assert os.path.islink("lnk") and os.readlink("lnk") == "real"
        assert (tmp_path / "real" / "summary.json").is_file()
        assert sorted(os.listdir(tmp_path)) == ["lnk", "real"], os.listdir(tmp_path)
    from wmr_codegen.fsutil import check_output_dir

    assert check_output_dir(Path("lnk"), "simulate") == (tmp_path / "real").resolve()


# 10. Leftovers ---------------------------------------------------------------------------------------

@pytest.fixture
def private_tmpdir(tmp_path, monkeypatch):
    d = tmp_path / "TMPDIR"
    d.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(d))
    monkeypatch.setenv("TMPDIR", str(d))
    return d


def _sil_leftovers(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir() if p.name.startswith("wmr-sil-"))


def test_10_sil_scratch_directory_is_removed(tmp_path, private_tmpdir):
    code, _, err = cli("simulate", "--controller-impl", "c", "--duration", "0.005", "--no-plots", "--out", str(tmp_path / "run"))
    assert code == 0, err
    assert _sil_leftovers(private_tmpdir) == []


def test_10_sil_scratch_directory_is_removed_when_the_run_fails(tmp_path, private_tmpdir, monkeypatch):
    import wmr_codegen.cbuild as cbuild

    def no_compiler() -> str:
        raise cbuild.CompileError("no C compiler (cc, gcc or clang) on PATH")

    monkeypatch.setattr(cbuild, "compiler", no_compiler)
    monkeypatch.setattr(cbuild, "compile_shared", lambda *a, **k: no_compiler())
    code, _, err = cli("simulate", "--controller-impl", "c-float", "--duration", "0.005", "--no-plots", "--out", str(tmp_path / "run"))
    assert code == 1 and "no C compiler" in err and "Traceback" not in err, err
    assert _sil_leftovers(private_tmpdir) == []
    assert not (tmp_path / "run").exists()


# 11. One kind never replaces another ------------------------------------------------------------------

def _fake_output(d: Path, kind: str | None) -> dict[str, str]:
    d.mkdir()
    manifest = {"generator": "wmr-codegen", **({"kind": kind} if kind else {})}
    (d / "manifest.json").write_text(json.dumps(manifest))
    (d / "precious.csv").write_text("1,2,3\n")
    return tree(d)


@pytest.mark.parametrize(
    "have, command",
    [("simulate", "generate"), ("reproduce", "generate"), ("generate", "simulate"), ("reproduce", "simulate"),
     (None, "simulate"), ("simulate", "reproduce"), ("generate", "reproduce")],
)
def test_11_kind_mismatch_is_refused(tmp_path, have, command):
    out = tmp_path / "out"
    before = _fake_output(out, have)
    args = {"generate": ["generate", "--quiet"], "simulate": ["simulate", "--duration", "0.01"], "reproduce": ["reproduce"]}[command]
    code, _, err = cli(*args, "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and f"'{have or 'generate'}' output" in line and f"not a '{command}' one" in line, line
    assert tree(out) == before


def test_11_same_kind_is_replaced(tmp_path):
    out = tmp_path / "out"
    _fake_output(out, "simulate")
    code, _, err = cli("simulate", "--duration", "0.01", "--no-plots", "--out", str(out))
    assert code == 0, err
    assert not (out / "precious.csv").exists() and json.loads((out / "manifest.json").read_text())["kind"] == "simulate"


def test_11_generate_writes_its_kind(repo):
    assert json.loads((repo / "generated" / "manifest.json").read_text())["kind"] == "generate"


# 12. Minor ---------------------------------------------------------------------------------------------

def test_12_a_20000_element_array_gives_a_short_line(tmp_path):
    f = params_file(tmp_path, m_c="[" + ", ".join(["1.0"] * 20000) + "]")
    code, _, err = cli("generate", "--params", str(f), "--out", str(tmp_path / "gen"))
    line = one_error_line(err)
    assert code == 2 and "key 'm_c'" in line and "chars]" in line


def test_12_control_characters_in_a_key_stay_on_one_line(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text(TABLE1 + '"evil\\nkey\\u001b[31m" = 1\n')
    code, _, err = cli("generate", "--params", str(f), "--out", str(tmp_path / "gen"))
    assert code == 2 and "unknown key" in one_error_line(err) and "\x1b" not in err


def test_12_utf8_bom_is_accepted(tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf" + TABLE1.encode())
    assert load_params(f) == load_params()


def test_12_collocation_stall_prints_one_line_not_the_argument_dump(monkeypatch, capfd):
    import wmr_codegen.sim.runner as runner
    from wmr_codegen import Model
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.sim.scenario import load_scenario

    original = runner.integrator_options
    # One Newton iteration: collocation's rootfinder fails at once, as it does after a long stall.
    monkeypatch.setattr(
        runner, "integrator_options",
        lambda name, chunk, steps: {**original(name, chunk, steps), "rootfinder_options": {"max_iter": 1}},
    )
    model = Model.load()
    res = runner.simulate_continuous(
        model, build_controller(model, load_config()), load_scenario("example1").replace(duration=1.0), integrator="collocation"
    )
    captured = capfd.readouterr()
    assert res.status == "stopped" and "\n" not in res.message and "rootfinder" in res.message
    assert "Input 0" not in captured.err and len(captured.err) < 200, captured.err[:500]
    assert res.t.size >= 1  # what was computed is kept


def test_parameter_keys_are_the_tested_ones():
    assert set(PARAMETER_KEYS) == {"m_c", "I_c", "a", "c", "m_w", "I_w", "I_D", "b", "r"}
