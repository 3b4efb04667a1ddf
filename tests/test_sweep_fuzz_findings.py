"""Regressions from the independent fuzz of `wmr-codegen sweep` (tests/fuzz_sweep.py): each was a traceback."""
from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from _badinput import one_error_line

SPEC = """scenario = {scenario}
runs = 4
seed = 3
chunk = 2
duration = 0.1
{top}
[[controller]]
name = "golden"
[vary]
slip_scale = [0.0, 2.0]
tau_max = 30.0
{vary_extra}
{success}
"""
SUCCESS = "[success]\nmax_abs_e = 0.05\nmax_abs_tau = 2.0"


def _sweep(tmp_path, *extra: str, spec: str | None = None) -> subprocess.CompletedProcess:
    f = tmp_path / "spec.toml"
    if spec is not None:
        f.write_text(spec)
    return subprocess.run([sys.executable, "-m", "wmr_codegen.cli", "sweep", "--spec", str(f), "--out", str(tmp_path / "out"),
                           "--no-progress", *extra], capture_output=True, text=True, timeout=300)


def _text(scenario='"example1"', vary_extra="", success=SUCCESS, top="") -> str:
    return SPEC.format(scenario=scenario, vary_extra=vary_extra, success=success, top=top)


@pytest.mark.parametrize("text, key", [
    (_text(success="", top="success = 7"), "success"),
    (_text(success="", top="success = [1.0, 2.0]"), "success"),
    (_text(success="", top="success = true"), "success"),
    (_text(vary_extra="params = 7"), "vary.params"),
    (_text(scenario='"' + "x" * 5000 + '"'), "scenario"),
    (_text().replace('name = "golden"', "name = 5"), "controller[0].name"),
    (_text().replace('name = "golden"', "name = { a = 1 }"), "controller[0].name"),
    (_text().replace('name = "golden"', 'name = "' + "n" * 100000 + '"'), "controller[0].name"),
    (_text().replace("max_abs_e = 0.05", "max_abs_e = 1e308"), "success.max_abs_e"),
])
def test_a_spec_value_of_the_wrong_shape_is_one_line(tmp_path, text, key):
    proc = _sweep(tmp_path, spec=text)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert f"key '{key}'" in one_error_line(proc.stderr)
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def golden(tmp_path_factory):
    d = tmp_path_factory.mktemp("golden")
    (d / "spec.toml").write_text(_text())
    proc = _sweep(d)
    assert proc.returncode in (0, 1), proc.stderr
    return d


def _copy(golden, tmp_path):
    shutil.copy(golden / "spec.toml", tmp_path / "spec.toml")
    shutil.copytree(golden / "out", tmp_path / "out")


def test_resume_over_a_manifest_that_is_not_a_table_is_one_line(golden, tmp_path):
    _copy(golden, tmp_path)
    (tmp_path / "out" / "manifest.json").write_text("null")
    proc = _sweep(tmp_path, "--resume")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and "manifest" in one_error_line(proc.stderr)


def test_resume_over_a_damaged_chunk_names_it_and_changes_nothing(golden, tmp_path):
    _copy(golden, tmp_path)
    chunk = sorted((tmp_path / "out" / "chunks").iterdir())[0]
    chunk.write_bytes(chunk.read_bytes()[:100])
    (tmp_path / "out" / "results.parquet").unlink()
    before = {p.name: p.read_bytes() for p in (tmp_path / "out" / "chunks").iterdir()}
    proc = _sweep(tmp_path, "--resume")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert chunk.name in one_error_line(proc.stderr) and "delete it" in proc.stderr
    assert {p.name: p.read_bytes() for p in (tmp_path / "out" / "chunks").iterdir()} == before


def test_more_local_workers_than_the_machine_can_hold_is_one_line(tmp_path):
    (tmp_path / "spec.toml").write_text(_text())
    proc = _sweep(tmp_path, "--workers", "1000000")
    assert proc.returncode == 2 and "key '--workers'" in one_error_line(proc.stderr)
    assert not (tmp_path / "out").exists()


def test_a_local_cluster_leaves_no_scratch_space_behind(tmp_path):
    """Dask's default scratch directory ($TMPDIR/dask-scratch-space) stayed after the sweep."""
    import os

    pytest.importorskip("dask.distributed")
    (tmp_path / "spec.toml").write_text(_text())
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    f = tmp_path / "spec.toml"
    proc = subprocess.run([sys.executable, "-m", "wmr_codegen.cli", "sweep", "--spec", str(f), "--out", str(tmp_path / "out"),
                           "--no-progress", "--workers", "1"], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "TMPDIR": str(tmp)})
    assert proc.returncode in (0, 1), proc.stderr
    assert list(tmp.iterdir()) == []
