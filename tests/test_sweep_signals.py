"""Issue 16, signals during a sweep: SIGTERM (exit 143) and SIGINT (130) are acted on at the next safe
point, between chunks and every few runs within a long one, even when the signal's exception was lost
(as a C extension loses it); one line says so, the chunks saved are kept, and --resume finishes the same
results. Before the fix a second `interrupted` line was printed, a lost exception let the sweep run to
its end, and a long chunk was finished before the signal was acted on."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

import wmr_codegen
import wmr_codegen.sim.sweep.run as sweep_run
from _badinput import cli
from wmr_codegen import interrupt
from wmr_codegen.interrupt import Terminated
from wmr_codegen.sim.compiled import ClosedLoop
from wmr_codegen.sim.sweep.run import CHUNKS

pytestmark = pytest.mark.interrupts  # in-process signals: main's 130 is what they assert

SPEC = """
scenario = "example1"
duration = {duration}
runs = {runs}
chunk = {chunk}
[[controller]]
name = "p"
[vary]
slip_scale = [0.0, 2.0]
[vary.params]
m_c = [0.7, 1.3]
[success]
max_abs_e = 1.0
max_abs_tau = 30.0
"""
EXIT = {signal.SIGTERM: 143, signal.SIGINT: 130}
SAID = {signal.SIGTERM: "wmr-codegen: terminated (SIGTERM); ", signal.SIGINT: "wmr-codegen: interrupted; "}
# The CLI with a line on stdout when the first runs of a chunk start, and shorter calls between
# safe points (SAFE_POINT_RUN_SAMPLES: about 0.3 s here instead of about 1 s), so that a signal
# lands inside a chunk and the test does not depend on this machine's speed.
LONG_CHUNK_DRIVER = r"""
import sys
import wmr_codegen.sim.sweep.run as run
from wmr_codegen.sim.compiled import ClosedLoop
run.SAFE_POINT_RUN_SAMPLES = 2_000_000
original = ClosedLoop.run_metrics
def announced(self, runs, *a, **k):
    print("RUNNING", len(runs), flush=True)
    return original(self, runs, *a, **k)
ClosedLoop.run_metrics = announced
from wmr_codegen.cli import main
sys.exit(main(sys.argv[1:]))
"""


def spec_file(directory: Path, duration: float, runs: int, chunk: int) -> Path:
    f = directory / "spec.toml"
    f.write_text(SPEC.format(duration=duration, runs=runs, chunk=chunk))
    return f


def lose(sig: int) -> None:
    """Receive `sig` and swallow the exception its handler raises, as a C extension would."""
    if signal.getsignal(sig) in (signal.SIG_DFL, signal.SIG_IGN, None):
        pytest.skip("the handlers of terminate_as_interrupt() are not installed here")
    try:
        os.kill(os.getpid(), sig)
        time.sleep(1.0)  # the handler runs in this thread, at once
    except KeyboardInterrupt:  # Terminated too
        pass


def saved(out: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (out / CHUNKS).iterdir()}


def _figures(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=["backend", "success"], errors="ignore").reset_index(drop=True)


# In-process: a lost exception -------------------------------------------------------------------------

def test_a_lost_signal_stops_the_sweep_after_the_chunk_and_resume_finishes_the_same(tmp_path):
    spec, out = spec_file(tmp_path, 0.5, 8, 2), tmp_path / "sweep"
    reference = wmr_codegen.sweep(spec, None, threads=1, progress=False)
    seen = []

    def first_chunk_then_signal(task) -> None:
        seen.append(task.name)
        if len(seen) == 1:
            lose(signal.SIGTERM)

    with interrupt.terminate_as_interrupt():
        with pytest.raises(Terminated):
            wmr_codegen.sweep(spec, out, threads=1, progress=False, on_chunk=first_chunk_then_signal)
    kept = saved(out)
    assert list(kept) == seen and not (out / "results.parquet").exists()
    resumed = wmr_codegen.sweep(spec, out, threads=1, progress=False, resume=True, report=False)
    assert resumed.attrs["computed_chunks"] == 3 and {n: saved(out)[n] for n in kept} == kept
    pd.testing.assert_frame_equal(_figures(resumed), _figures(reference))


def test_a_lost_signal_inside_a_long_chunk_is_acted_on_before_the_chunk_ends(tmp_path, monkeypatch):
    spec, out = spec_file(tmp_path, 0.5, 32, 32), tmp_path / "sweep"
    monkeypatch.setattr(sweep_run, "SAFE_POINT_RUN_SAMPLES", 1, raising=False)  # a safe point every vector
    original, calls = ClosedLoop.run_metrics, []

    def first_call_then_signal(self, runs, *args, **kwargs):
        calls.append(len(runs))
        figures = original(self, runs, *args, **kwargs)
        if len(calls) == 1:
            lose(signal.SIGTERM)
        return figures

    monkeypatch.setattr(ClosedLoop, "run_metrics", first_call_then_signal)
    with interrupt.terminate_as_interrupt():
        with pytest.raises(Terminated):
            wmr_codegen.sweep(spec, out, threads=1, progress=False)
    assert len(calls) == 1 and calls[0] < 32, calls
    assert saved(out) == {}


def test_a_chunk_in_several_calls_gives_the_same_rows(tmp_path, monkeypatch):
    spec = sweep_run.resolve_spec(spec_file(tmp_path, 0.5, 20, 20))
    task = sweep_run.tasks(spec)[0]
    whole = sweep_run.run_chunk(task, threads=2)
    monkeypatch.setattr(sweep_run, "SAFE_POINT_RUN_SAMPLES", 1, raising=False)
    pd.testing.assert_frame_equal(sweep_run.run_chunk(task, threads=2), whole)


# The CLI, a real signal -------------------------------------------------------------------------------

@pytest.fixture
def start(tmp_path):
    """start(*args, driver=None): the CLI in a process group of its own; the group is killed in teardown."""
    procs: list[subprocess.Popen] = []

    def _start(*args: str, driver: str | None = None) -> subprocess.Popen:
        cmd = [sys.executable, "-c", driver] if driver else [sys.executable, "-m", "wmr_codegen.cli"]
        p = subprocess.Popen([*cmd, *args], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        procs.append(p)
        return p

    yield _start
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)


def wait_until(pred, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        assert proc.poll() is None, f"exited early with {proc.returncode}: {proc.stderr.read()}"
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def one_signal_line(err: str, sig: int, out: Path) -> None:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith(SAID[sig]) and f"the chunks saved in {out} are kept" in lines[0] and "--resume" in lines[0], err


# Both are slow (a 96-run sweep in a process of its own, and its resume): the in-process tests above
# prove a signal between chunks keeps them and --resume finishes the same; -m slow adds the real signals.
@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_between_chunks_is_one_line_keeps_the_chunks_and_resume_finishes_the_same(tmp_path, start, sig):
    # 12 chunks of 8 runs of 100 s: about 0.1 s each here, so that the signal lands mid-sweep
    spec, out = spec_file(tmp_path, 100.0, 96, 8), tmp_path / "sweep"
    proc = start("sweep", "--spec", str(spec), "--out", str(out), "--no-progress", "--threads", "1")
    wait_until(lambda: (out / CHUNKS).is_dir() and any(p.suffix == ".parquet" for p in (out / CHUNKS).iterdir()), proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == EXIT[sig] and "Traceback" not in err, (proc.returncode, err)
    one_signal_line(err, sig, out)
    kept = saved(out)
    assert 1 <= len(kept) < 12 and all(n.endswith(".parquet") and not n.startswith(".") for n in kept), kept
    assert not (out / "results.parquet").exists()
    code, stdout, err = cli("sweep", "--spec", str(spec), "--out", str(out), "--resume", "--no-progress")
    assert code == 0 and f"{12 - len(kept)} chunks computed" in stdout, err
    assert {n: saved(out)[n] for n in kept} == kept
    reference = wmr_codegen.sweep(spec, None, progress=False)
    pd.testing.assert_frame_equal(_figures(pd.read_parquet(out / "results.parquet")), _figures(reference), check_dtype=False)


# Slow (a 1024-run chunk): the in-process test_a_lost_signal_inside_a_long_chunk_is_acted_on_before_the_chunk_ends
# proves the same safe points within a call.
@pytest.mark.slow
def test_sigterm_inside_a_long_chunk_is_acted_on_within_a_call_not_at_the_chunk_end(tmp_path, start):
    # one chunk of 1024 runs of 50 s: about 7 s of one core here, in calls of 40 runs (0.3 s)
    spec, out = spec_file(tmp_path, 50.0, 1024, 1024), tmp_path / "sweep"
    proc = start("sweep", "--spec", str(spec), "--out", str(out), "--no-progress", "--threads", "1", driver=LONG_CHUNK_DRIVER)
    assert proc.stdout.readline().startswith("RUNNING")
    time.sleep(0.2)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    elapsed = time.monotonic() - t0
    assert elapsed < 4.0, f"acted on after {elapsed:.1f} s"
    assert proc.returncode == 143 and "Traceback" not in err, (proc.returncode, err)
    one_signal_line(err, signal.SIGTERM, out)
    assert saved(out) == {} and not (out / "results.parquet").exists()
