"""Issue 10, leftovers: SIGTERM is handled like SIGINT. A signal during `generate`,
`reproduce` or a C-in-the-loop `simulate` leaves no temporary directory, and the
previous output is intact."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wmr_codegen.interrupt import Terminated, signals_blocked, terminate_as_interrupt

pytestmark = pytest.mark.interrupts  # in-process signals: main's 130 is what they assert

# A driver that runs the CLI with the directory fill slowed down after it is complete, so
# that the signal lands while the temporary directory exists (generate fills it in ms).
SLOW_FILL = r"""
import sys, time
import wmr_codegen.fsutil as fs
import wmr_codegen.generate as gen
original = fs.write_directory_atomically
def slow(target, fill, kind=None):
    def filled_then_wait(tmp):
        fill(tmp)
        print("FILLED", flush=True)
        time.sleep(120)
    return original(target, filled_then_wait, kind)
fs.write_directory_atomically = gen.write_directory_atomically = slow
from wmr_codegen.cli import main
sys.exit(main(sys.argv[1:]))
"""


def tree(d: Path) -> dict[str, str]:
    return {p.relative_to(d).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.rglob("*")) if p.is_file()}


def leftovers(parent: Path, name: str) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(f".{name}."))


def start(args: list[str], cwd: Path, driver: str | None = None, env: dict | None = None) -> subprocess.Popen:
    cmd = [sys.executable, "-c", driver, *args] if driver else [sys.executable, "-m", "wmr_codegen.cli", *args]
    return subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, **(env or {})})


def wait_until(pred, timeout: float = 120.0, proc: subprocess.Popen | None = None) -> None:
    t0 = time.monotonic()
    while not pred():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"exited early with {proc.returncode}: {proc.stderr.read()}")
        if time.monotonic() - t0 > timeout:
            raise AssertionError("timed out")
        time.sleep(0.05)


EXIT = {signal.SIGTERM: 128 + signal.SIGTERM, signal.SIGINT: 130}


def finish(proc: subprocess.Popen, sig: int) -> str:
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == EXIT[sig], (proc.returncode, err)
    assert "Traceback" not in err, err
    return err


# The SIGTERM variant is slow: both signals take the same path (interrupt.py), so the default run
# keeps SIGINT and `-m slow` adds SIGTERM.
@pytest.mark.parametrize("sig", [pytest.param(signal.SIGTERM, marks=pytest.mark.slow), signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_while_generate_fills_its_directory(tmp_path, repo, sig):
    out = tmp_path / "gen"
    shutil.copytree(repo / "generated", out)
    before = tree(out)
    proc = start(["generate", "--out", str(out)], tmp_path, driver=SLOW_FILL)
    assert proc.stdout.readline().strip() == "FILLED"
    assert len(leftovers(tmp_path, "gen")) == 1  # the complete temporary directory exists now
    err = finish(proc, sig)
    assert ("terminated" if sig == signal.SIGTERM else "interrupted") in err
    assert leftovers(tmp_path, "gen") == [] and tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gen"]


def test_sigterm_during_the_derivation(tmp_path, repo):
    out = tmp_path / "gen"
    shutil.copytree(repo / "generated", out)
    before = tree(out)
    proc = start(["generate", "--out", str(out)], tmp_path)
    time.sleep(1.5)  # importing and deriving: nothing written yet
    finish(proc, signal.SIGTERM)
    assert tree(out) == before and sorted(p.name for p in tmp_path.iterdir()) == ["gen"]


def _reproduce_case(tmp_path: Path, sig: int) -> None:
    out = tmp_path / "rep"
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps({"generator": "wmr-codegen", "kind": "reproduce"}))
    (out / "report.md").write_text("the previous report\n")
    before = tree(out)
    proc = start(["reproduce", "--out", str(out)], tmp_path)

    def first_run_written() -> bool:
        tmps = [tmp_path / n for n in leftovers(tmp_path, "rep")]
        return any((t / r).is_dir() and any((t / r).iterdir()) for t in tmps if t.is_dir() for r in os.listdir(t))

    wait_until(first_run_written, proc=proc)
    finish(proc, sig)
    assert leftovers(tmp_path, "rep") == [], "a temporary directory was left behind"
    assert tree(out) == before


def test_sigterm_during_reproduce_leaves_no_temporary_directory(tmp_path):
    _reproduce_case(tmp_path, signal.SIGTERM)


def test_sigint_during_reproduce_leaves_no_temporary_directory(tmp_path):
    _reproduce_case(tmp_path, signal.SIGINT)


def test_sigterm_during_a_c_in_the_loop_run_removes_the_sil_scratch(tmp_path):
    tmpdir = tmp_path / "TMPDIR"
    tmpdir.mkdir()
    out = tmp_path / "run"
    proc = start(
        ["simulate", "--controller-impl", "c", "--duration", "120", "--no-plots", "--out", str(out)],
        tmp_path, env={"TMPDIR": str(tmpdir)},
    )
    wait_until(lambda: any(p.name.startswith("wmr-sil-") for p in tmpdir.iterdir()), proc=proc)
    time.sleep(1.0)  # compiling or stepping: either way the scratch directory must go
    finish(proc, signal.SIGTERM)
    assert [p.name for p in tmpdir.iterdir() if p.name.startswith("wmr-sil-")] == []
    assert not out.exists() and leftovers(tmp_path, "run") == []


def test_signals_are_held_while_an_output_is_swapped():
    """A SIGTERM inside signals_blocked() arrives only when the block ends."""
    with terminate_as_interrupt():
        reached_end_of_block = False
        with pytest.raises(Terminated):
            with signals_blocked():
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)
                reached_end_of_block = True
        assert reached_end_of_block
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
