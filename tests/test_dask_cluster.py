"""A sweep on a real Dask cluster that loses a worker: scheduler and two workers as OS processes, loopback only.

`dask scheduler`, two `dask worker` and `wmr-codegen sweep --scheduler` are the venv's own commands,
each a process group of its own. One worker is killed with SIGKILL to its whole group (nanny and
worker) while it computes a chunk, after a chunk it computed has been saved.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from itertools import product
from pathlib import Path

import pandas as pd
import pytest

BIN = Path(sys.executable).parent
PRELOAD = Path(__file__).with_name("dask_chunk_log.py")  # `dask worker --preload`: a line per chunk computation
LOG_ENV = "WMR_CODEGEN_TEST_CHUNK_LOG"  # the file it appends to
LOOPBACK = "127.0.0.1"

# Modelled on the packaged robustness spec, short: 500 design points x 2 controllers in 10 chunks of
# 100 runs, each chunk about half a second of one core, so that a worker can be killed mid-sweep.
SPEC = """
scenario = "example1"
duration = 4.0
runs = 1000
seed = 2024
chunk = 100

[[controller]]
name = "proposed (smooth)"
config = "controller_smooth.toml"

[[controller]]
name = "linear [11]"
config = "controller_smooth.toml"
law = "linear"

[vary]
slip_scale = [0.0, 2.0]
tau_max = 30.0

[vary.params]
m_c = [0.7, 1.3]
I_c = [0.7, 1.3]
m_w = [0.7, 1.3]
I_w = [0.7, 1.3]

[vary.noise]
position = [0.0, 2e-5]
heading = [0.0, 2e-5]
wheel_speed = [0.0, 0.002]

[success]                      # loose for a 4 s run, so that about half succeed
max_abs_e = 0.25
max_abs_tau = 30.0
max_tau_variation = 1.0
"""
CONTROLLERS = ("proposed (smooth)", "linear [11]")
POINTS, CHUNKS = 500, 10
# How long a chunk is saved before its worker may be killed: many times what the sweep's release
# of that result (a message to the scheduler, sent just before saving) takes on loopback.
RELEASE_GRACE_S = 0.3
TIMEOUT_S = 240  # any one wait; the whole test takes about 20 s here


@pytest.fixture
def start(tmp_path):
    """start(name, *cmd): a process in a session (process group) of its own, output to tmp_path/name.log.

    Teardown, also on failure: SIGTERM to every group, then SIGKILL to the ones left, bounded waits.
    """
    procs: list[subprocess.Popen] = []

    def _start(name: str, *cmd, env=None) -> subprocess.Popen:
        with open(tmp_path / f"{name}.log", "wb") as log:
            p = subprocess.Popen([str(c) for c in cmd], stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                 cwd=tmp_path, env=env, start_new_session=True)
        procs.append(p)
        return p

    yield _start
    for sig, wait_s in ((signal.SIGTERM, 10), (signal.SIGKILL, 10)):
        for p in procs:
            _signal_group(p, sig)
        for p in procs:
            try:
                p.wait(timeout=wait_s)
            except subprocess.TimeoutExpired:
                pass


def _signal_group(p: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)  # the group outlives its leader while the nanny's worker lives
    except ProcessLookupError:
        pass


def _tail(path: Path, n: int = 3000) -> str:
    return path.read_text(errors="replace")[-n:] if path.exists() else f"({path.name}: nothing)"


def _wait(what: str, ready, timeout: float = 60.0, interval: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = ready()
        if value:
            return value
        time.sleep(interval)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}")


def _address(scheduler_file: Path) -> str | None:
    try:
        return json.loads(scheduler_file.read_text()).get("address")
    except (OSError, ValueError):  # not there yet, or half written
        return None


def _events(log: Path) -> list[dict]:
    if not log.exists():
        return []
    return [json.loads(line) for line in log.read_text().splitlines() if line.endswith("}")]


def _listening_addresses(pids: list[int]) -> set[str]:
    import psutil  # a dependency of distributed

    out = set()
    for pid in pids:
        root = psutil.Process(pid)
        for proc in [root, *root.children(recursive=True)]:
            conns = proc.net_connections(kind="inet") if hasattr(proc, "net_connections") else proc.connections(kind="inet")
            out |= {c.laddr.ip for c in conns if c.status == psutil.CONN_LISTEN}
    return out


# Slow (a scheduler and two worker processes of their own, one killed): test_sweep's LocalCluster run
# proves the Dask path gives the local rows in the default run.
@pytest.mark.slow
def test_a_sweep_on_a_cluster_that_loses_a_worker_equals_the_local_run_with_nothing_lost_or_computed_twice(tmp_path, start):
    """The sweep finishes on the surviving worker and its results equal a local run's, exactly.

    (a) Equal: results.parquet of the cluster run equals that of `wmr-codegen sweep` without a
        scheduler, row by row, in every column, exactly. No column is a timing: the sweep's wall
        time is only in the table's attrs ("wall_s") and in report.md, which are not compared.
    (b) Nothing lost: every (design point, controller) is a row exactly once, and every run_id.
    (c) Nothing computed twice. A chunk's *computation* is one call of the sweep's chunk function
        on a worker; the preload logs when each begins and ends, with the worker's process group.
        A chunk is computed twice when
          - a computation of it begins after its file was saved in chunks/ (the sweep had its
            result, so computing it again is waste), or
          - one worker computes it twice, or
          - its file is saved more than once (watched: name -> inode and mtime, every 20 ms,
            and the sweep's own count of chunks computed).
        Not computed twice, but a legitimate re-run: the chunk the killed worker was computing, and
        any result that was only in its memory; the survivor computes those again before they are
        saved. The test checks that this path was taken: the survivor computes the chunk the killed
        worker had begun (unless that one ended in the instant between the look and the kill).
        The worker is killed only once a chunk it computed has been saved for RELEASE_GRACE_S: the
        sweep lets the cluster forget a result by a message to the scheduler, sent just before the
        chunk is saved, and a worker lost before that message arrives legitimately takes the result
        with it.
    """
    dask, wmr = BIN / "dask", BIN / "wmr-codegen"
    assert dask.exists() and wmr.exists(), f"no {dask} or {wmr}: pip install -e \".[test]\" (it has dask[distributed])"
    spec = tmp_path / "cluster_spec.toml"
    spec.write_text(SPEC)
    log = tmp_path / "chunk_computations.jsonl"
    env = {**os.environ, LOG_ENV: str(log)}

    # the cluster: a scheduler on a free loopback port (the OS picks it), two one-thread workers
    sched_file = tmp_path / "scheduler.json"
    # --no-dashboard keeps an HTTP server (health, metrics) on 0.0.0.0: the loopback address binds it too
    http = ("--no-dashboard", "--dashboard-address", f"{LOOPBACK}:0")
    scheduler = start("scheduler", dask, "scheduler", "--host", LOOPBACK, "--port", "0", *http,
                      "--scheduler-file", sched_file, env=env)
    address = _wait("the scheduler's address", lambda: _address(sched_file))
    assert address.startswith(f"tcp://{LOOPBACK}:"), address
    workers = [start(f"worker{i}", dask, "worker", address, "--host", LOOPBACK, "--nworkers", "1", "--nthreads", "1", *http,
                     "--death-timeout", "60", "--local-directory", tmp_path / "dask-scratch",
                     "--preload", PRELOAD, env=env) for i in range(2)]
    from dask.distributed import Client

    with Client(address, timeout=60) as client:
        client.wait_for_workers(2, timeout=60)
    assert _listening_addresses([scheduler.pid] + [w.pid for w in workers]) == {LOOPBACK}

    # the sweep through the CLI; watch chunks/ and the computations; kill one worker mid-way
    out = tmp_path / "on-cluster"
    sweep = start("sweep", wmr, "sweep", "--spec", spec, "--scheduler", address, "--out", out, "--no-progress", env=env)
    chunks = out / "chunks"
    identities: dict[str, set[tuple[int, int]]] = {}

    def watch() -> set[str]:
        saved = set()
        for p in chunks.glob("*.parquet") if chunks.exists() else ():
            try:
                st = p.stat()
            except FileNotFoundError:
                continue
            identities.setdefault(p.name, set()).add((st.st_ino, st.st_mtime_ns))
            saved.add(p.name)
        return saved

    by_group = {w.pid: w for w in workers}
    victim = cut_off = None
    deadline = time.monotonic() + TIMEOUT_S
    while victim is None:
        assert time.monotonic() < deadline, "no moment to kill a worker mid-sweep"
        assert sweep.poll() is None, f"the sweep ended before a worker could be killed:\n{_tail(tmp_path / 'sweep.log')}"
        saved = watch()
        now = time.time()
        for group, w in by_group.items():
            mine = [e for e in _events(log) if e["pgid"] == group]
            if not mine or mine[-1]["event"] != "start":
                continue  # not computing now
            done = {e["chunk"] for e in mine if e["event"] == "end"} & saved
            if any((chunks / c).stat().st_mtime < now - RELEASE_GRACE_S for c in done) and len(saved) < CHUNKS:
                assert _listening_addresses([sweep.pid] + list(by_group)) == {LOOPBACK}
                os.killpg(group, signal.SIGKILL)
                victim, cut_off, saved_at_kill = w, mine[-1]["chunk"], saved
                break
        time.sleep(0.02)
    victim.wait(timeout=30)
    while sweep.poll() is None:
        assert time.monotonic() < deadline, f"the sweep did not finish on the survivor:\n{_tail(tmp_path / 'sweep.log')}"
        watch()
        time.sleep(0.02)
    saved = watch()
    sweep_log = (tmp_path / "sweep.log").read_text(errors="replace")
    assert sweep.returncode == 0, f"{sweep_log[-3000:]}\n{_tail(tmp_path / 'scheduler.log')}"
    survivor = next(w for w in workers if w is not victim)
    assert survivor.poll() is None, _tail(tmp_path / f"worker{workers.index(survivor)}.log")

    # (a) equal to a local run, every column, exactly
    local = tmp_path / "local"
    subprocess.run([str(wmr), "sweep", "--spec", str(spec), "--out", str(local), "--no-progress"], check=True,
                   capture_output=True, timeout=TIMEOUT_S)
    on_cluster, here = pd.read_parquet(out / "results.parquet"), pd.read_parquet(local / "results.parquet")
    pd.testing.assert_frame_equal(on_cluster, here, check_exact=True)

    # (b) nothing lost
    assert len(on_cluster) == POINTS * len(CONTROLLERS)
    assert sorted(on_cluster["run_id"]) == list(range(POINTS * len(CONTROLLERS)))
    keys = list(zip(on_cluster["point"], on_cluster["controller"]))
    assert len(set(keys)) == len(keys) and set(keys) == set(product(range(POINTS), CONTROLLERS))

    # (c) nothing computed twice
    events = _events(log)
    assert len(saved) == CHUNKS and not [p.name for p in chunks.iterdir() if not p.name.endswith(".parquet")]
    assert {n: len(i) for n, i in identities.items() if len(i) != 1} == {}, "a chunk file was saved twice"
    assert f"{CHUNKS} chunks computed" in sweep_log
    assert {e["chunk"] for e in events if e["event"] == "end"} == saved, "the preload saw no computation (run_chunk renamed?)"
    saved_at = {n: (chunks / n).stat().st_mtime for n in saved}
    late = [e for e in events if e["event"] == "start" and e["t"] > saved_at[e["chunk"]]]
    assert late == [], "computed again after its chunk was saved"
    starts = [(e["chunk"], e["pgid"]) for e in events if e["event"] == "start"]
    assert len(set(starts)) == len(starts), "a worker computed a chunk twice"
    # the kill happened mid-sweep, after the victim had saved work, and its unfinished chunk was re-run
    victim_ended = {e["chunk"] for e in events if e["pgid"] == victim.pid and e["event"] == "end"}
    assert victim_ended & saved_at_kill and len(saved_at_kill) < CHUNKS
    # (unless it ended in the few microseconds between the look and the kill)
    assert (cut_off, survivor.pid) in starts or cut_off in victim_ended
