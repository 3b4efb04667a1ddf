"""Helpers of the bad-input tests of issue 10 (test_hardening_*.py, test_properties_*.py).

Each refused input ends in one line on stderr and exit 2. Only names that existed before
that fix are imported here, so that the tests also run (and fail, class by class) against
the code before it.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import os
from pathlib import Path

import numpy as np

from wmr_codegen.cli import main
from wmr_codegen.params import default_params_path

TABLE1 = default_params_path().read_text()
MAX_HIDDEN = 1000  # wmr_codegen.controller.config.MAX_HIDDEN, checked in test_hardening_runs.py
MAX_TOML_BYTES = 1 << 20  # wmr_codegen.tomlio.MAX_TOML_BYTES, checked in test_hardening_files.py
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
