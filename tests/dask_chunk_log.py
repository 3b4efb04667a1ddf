"""A `dask worker --preload` for tests/test_dask_cluster.py: a line per chunk computation.

It wraps `wmr_codegen.sim.sweep.run.run_chunk` in the worker process (a task unpickles the
function by its module and name, so it gets the wrapper) and appends to the file named by
WMR_CODEGEN_TEST_CHUNK_LOG one JSON line when a computation begins and one when it ends:
{"event": "start"|"end", "chunk": ..., "pid": ..., "pgid": ..., "t": time.time()}.
Nothing else changes: the wrapper returns what run_chunk returns.
"""
from __future__ import annotations

import functools
import json
import os
import time

ENV = "WMR_CODEGEN_TEST_CHUNK_LOG"


def _record(event: str, chunk: str) -> None:
    line = json.dumps({"event": event, "chunk": chunk, "pid": os.getpid(), "pgid": os.getpgrp(), "t": time.time()})
    fd = os.open(os.environ[ENV], os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, (line + "\n").encode())  # one write of one short line: whole, never interleaved
        os.fsync(fd)
    finally:
        os.close(fd)


def dask_setup(worker) -> None:
    from wmr_codegen.sim.sweep import run

    original = run.run_chunk
    if getattr(original, "_logged", False):
        return

    @functools.wraps(original)
    def run_chunk(task, *args, **kwargs):
        _record("start", task.name)
        out = original(task, *args, **kwargs)
        _record("end", task.name)
        return out

    run_chunk._logged = True
    run.run_chunk = run_chunk
