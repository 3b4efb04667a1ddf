"""Issue 16, the sweep's own outputs: a Dask scheduler that does not answer or is misspelt, and --out
paths that cannot be written. Each is one line naming the option or the path, exit 2, within
seconds, and before anything is computed or written (before the fix: a traceback, after 30 s for
the scheduler, and an empty sweep folder left behind)."""
from __future__ import annotations

import errno
import json
import os
import shlex
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import wmr_codegen.sim.sweep.run as sweep_run
from _badinput import cli, one_error_line, tree
from test_hardening_outputs import _without_root_powers
from test_sweep_limits import spec_file

# Runs the sweep command once per --out given, in one process, and prints [exit code, stderr] for each.
DRIVER = r"""
import contextlib, io, json, sys
from wmr_codegen.cli import main
spec, *outs = sys.argv[1:]
for out in outs:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["sweep", "--spec", spec, "--no-progress", "--out", out])
    print(json.dumps([code, err.getvalue()]), flush=True)
"""


def _no_computing(monkeypatch) -> None:
    def computed(*args, **kwargs):
        raise AssertionError("a chunk was computed before the refusal")

    monkeypatch.setattr(sweep_run, "run_chunk", computed)


def _free_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --scheduler ---------------------------------------------------------------------------------------

def test_a_scheduler_that_does_not_answer_is_one_line_within_seconds(tmp_path):
    pytest.importorskip("distributed")
    spec, out = spec_file(tmp_path), tmp_path / "sweep"
    address = f"tcp://127.0.0.1:{_free_port()}"
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "wmr_codegen.cli", "sweep", "--spec", str(spec), "--no-progress",
                           "--scheduler", address, "--out", str(out)], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    elapsed = time.monotonic() - t0
    line = one_error_line(proc.stderr)
    assert proc.returncode == 2 and "key '--scheduler'" in line and address in line, line
    assert f"within {sweep_run.CONNECT_TIMEOUT_S:g} s" in line
    assert elapsed < sweep_run.CONNECT_TIMEOUT_S + 15, elapsed  # Dask's default waited 30 s
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spec.toml"]


@pytest.mark.parametrize("address, says", [
    ("foo://bar", "unknown address scheme"),
    ("tcp://", "missing port"),
    ("tcp://127.0.0.1:notaport", "invalid literal"),
    ("tcp://127.0.0.1:99999", "not in 1 ... 65535"),
    ("", "missing port"),
])
def test_a_malformed_scheduler_address_is_one_line_before_anything_is_written(tmp_path, monkeypatch, address, says):
    pytest.importorskip("distributed")
    _no_computing(monkeypatch)
    spec, out = spec_file(tmp_path), tmp_path / "sweep"
    code, _, err = cli("sweep", "--spec", str(spec), "--no-progress", "--scheduler", address, "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and "key '--scheduler'" in line and "not a Dask scheduler address" in line and says in line, line
    assert not out.exists()


def test_resume_with_a_scheduler_that_does_not_answer_leaves_the_sweep_as_it_was(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    import wmr_codegen

    monkeypatch.setattr(sweep_run, "CONNECT_TIMEOUT_S", 0.5, raising=False)
    spec, out = spec_file(tmp_path, chunk="2"), tmp_path / "sweep"

    def stop_after_one(task) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        wmr_codegen.sweep(spec, out, threads=1, progress=False, on_chunk=stop_after_one)
    before = tree(out)
    assert len([n for n in before if n.endswith(".parquet")]) == 1
    _no_computing(monkeypatch)
    code, _, err = cli("sweep", "--spec", str(spec), "--no-progress", "--resume", "--scheduler", f"tcp://127.0.0.1:{_free_port()}",
                       "--out", str(out))
    assert code == 2 and "key '--scheduler'" in one_error_line(err)
    assert tree(out) == before


# --out ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize(
    "make, fragment",
    [
        (lambda d: (d / "afile").write_text("x") and d / "afile", "exists and is not a directory"),
        (lambda d: (d / "afile").write_text("x") and d / "afile" / "sweep", "is not a directory"),
        (lambda d: Path("/proc/sweep"), "pseudo-filesystem"),
        (lambda d: Path("/proc/self/sweep"), "pseudo-filesystem"),
        (lambda d: Path("/sys/sweep"), "pseudo-filesystem"),
        (lambda d: (os.symlink(d / "nowhere", d / "dangling"), d / "dangling")[1], "dangling symbolic link"),
    ],
    ids=["a-file", "file-as-parent", "proc", "proc-self", "sys", "dangling-link"],
)
def test_out_paths_are_one_line_before_anything_is_computed(tmp_path, monkeypatch, make, fragment):
    spec = spec_file(tmp_path)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    target = make(work)
    _no_computing(monkeypatch)
    before = tree(tmp_path)
    code, _, err = cli("sweep", "--spec", str(spec), "--no-progress", "--out", str(target))
    line = one_error_line(err)
    assert code == 2 and fragment in line and str(target) in line, line
    assert tree(tmp_path) == before


def test_the_current_directory_is_a_fine_out_since_a_sweep_writes_in_place(tmp_path, monkeypatch):
    """`simulate --out .` is refused (it would rename the directory away); a sweep renames nothing."""
    spec = spec_file(tmp_path)
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    code, _, err = cli("sweep", "--spec", str(spec), "--no-progress", "--out", ".")
    assert code == 0, err
    assert json.loads((work / "manifest.json").read_text())["kind"] == "sweep" and (work / "results.parquet").is_file()


def _driver_results(proc: subprocess.CompletedProcess, n: int) -> list[tuple[int, str]]:
    assert "Traceback" not in proc.stderr, proc.stderr
    results = [tuple(json.loads(line)) for line in proc.stdout.splitlines()]
    assert len(results) == n, (proc.stdout, proc.stderr)
    return results


def test_a_read_only_mount_is_one_line_before_anything_is_computed(tmp_path):
    """A read-only tmpfs, mounted in a mount namespace of the test's own: read-only means read-only to root too."""
    unshare = shutil.which("unshare")
    mnt = tmp_path / "ro"
    mnt.mkdir()
    mount = f"mount -t tmpfs -o ro tmpfs {shlex.quote(str(mnt))}"
    if unshare is None or subprocess.run([unshare, "-rm", "sh", "-c", mount], capture_output=True, timeout=30).returncode != 0:
        pytest.skip("no unshare, or no mount namespace of our own here")
    spec = spec_file(tmp_path)
    run = f"{mount} && exec {shlex.join([sys.executable, '-c', DRIVER, str(spec), str(mnt), str(mnt / 'sweep')])}"
    proc = subprocess.run([unshare, "-rm", "sh", "-c", run], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    for (code, err), out in zip(_driver_results(proc, 2), (mnt, mnt / "sweep")):
        line = one_error_line(err)
        assert code == 2 and str(out) in line and "read-only file system" in line, line


def test_a_directory_without_write_permission_is_one_line():
    """As root, the command runs without CAP_DAC_OVERRIDE, so that permissions apply."""
    import tempfile

    base = Path(tempfile.mkdtemp(prefix="wmr-perm-", dir="/tmp"))
    try:
        os.chmod(base, 0o755)
        spec = spec_file(base)
        locked = base / "locked"
        locked.mkdir()
        os.chmod(locked, 0o555)
        cmd = [*_without_root_powers(), sys.executable, "-c", DRIVER, str(spec), str(locked), str(locked / "sweep")]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=base)
        for (code, err), out in zip(_driver_results(proc, 2), (locked, locked / "sweep")):
            line = one_error_line(err)
            assert code == 2 and str(out) in line and f"no write permission in {locked}" in line, line
        assert list(locked.iterdir()) == []
    finally:
        os.chmod(base / "locked", 0o755)
        shutil.rmtree(base)


def test_a_read_only_file_system_as_this_process_sees_it(tmp_path, monkeypatch):
    """Where neither a mount namespace nor setpriv is at hand: the calls that tell and meet a read-only
    mount behave as on one (access for writing and mkdir fail with EROFS, statvfs says ST_RDONLY)."""
    spec, ro = spec_file(tmp_path), tmp_path / "ro"
    ro.mkdir()
    under = lambda p: Path(os.path.abspath(p)) == ro or ro in Path(os.path.abspath(p)).parents  # noqa: E731
    access, mkdir, statvfs = os.access, os.mkdir, os.statvfs

    def ro_access(path, mode, *a, **k) -> bool:
        return False if under(path) and mode & os.W_OK else access(path, mode, *a, **k)

    def ro_mkdir(path, *a, **k) -> None:
        if under(path):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return mkdir(path, *a, **k)

    class ReadOnly:
        def __init__(self, real) -> None:
            self.real = real

        def __getattr__(self, name):
            return self.real.f_flag | os.ST_RDONLY if name == "f_flag" else getattr(self.real, name)

    monkeypatch.setattr(os, "access", ro_access)
    monkeypatch.setattr(os, "mkdir", ro_mkdir)
    monkeypatch.setattr(os, "statvfs", lambda p: ReadOnly(statvfs(p)) if under(p) else statvfs(p))
    _no_computing(monkeypatch)
    for out in (ro, ro / "sweep"):
        code, _, err = cli("sweep", "--spec", str(spec), "--no-progress", "--out", str(out))
        line = one_error_line(err)
        assert code == 2 and f"{ro} is on a read-only file system" in line, line
    assert list(ro.iterdir()) == []


def test_a_write_that_fails_after_the_checks_is_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    """The manifest cannot be written (a disk that fills between the check and the write): the
    directories made for the sweep go again."""
    spec, out = spec_file(tmp_path), tmp_path / "new" / "sweep"

    def full(path: Path, data) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)  # as write_file_atomically does, before its temporary file
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(sweep_run, "write_file_atomically", full, raising=False)
    _no_computing(monkeypatch)
    code, _, err = cli("sweep", "--spec", str(spec), "--no-progress", "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and str(out) in line and "No space left on device" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["spec.toml"]
