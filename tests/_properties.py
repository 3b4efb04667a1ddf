"""Property-based tests (hypothesis) of issue 10: whatever garbage goes in, one line comes out.

This module holds what test_properties_*.py share: the sandbox, `refused` and the value
strategies; the `box` fixture is in tests/conftest.py.

For the three TOML families (parameters, controller configuration, scenario) and
for the command-line values, bad values, types, shapes, sizes, nesting,
encodings and paths must all end in exit status 2 with one line on stderr that
names the file (and the key, where there is one), no traceback, and nothing
written or changed. Everything fails before the 2 s derivation, so each example
takes milliseconds. The default run takes the "default" profile (100 examples
a test); HYPOTHESIS_PROFILE=slow runs thousands (see tests/conftest.py).
"""
from __future__ import annotations

import hashlib
import json
import math
import shutil
import tempfile
from pathlib import Path

from hypothesis import strategies as st

from _badinput import cli, one_error_line
from wmr_codegen.params import default_params_path

REPO = Path(__file__).resolve().parents[1]
EXAMPLE1 = (REPO / "wmr_codegen/data/scenarios/example1.toml").read_text()


# The sandbox: inputs are rewritten per example; outputs must never change. -----------

class Sandbox:
    def __init__(self) -> None:
        self.root = Path(tempfile.mkdtemp(prefix="wmr-props-"))
        self.inputs = self.root / "inputs"
        self.outs = self.root / "outs"
        self.inputs.mkdir()
        self.outs.mkdir()
        for kind in ("generate", "simulate"):  # a previous output of each kind, to be kept intact
            d = self.outs / kind
            d.mkdir()
            (d / "manifest.json").write_text(json.dumps({"generator": "wmr-codegen", "kind": kind}))
            (d / "precious.txt").write_text(f"previous {kind} output\n")

    def snapshot(self) -> dict[str, str]:
        out = {}
        for p in sorted(self.outs.rglob("*")):
            rel = p.relative_to(self.outs).as_posix()
            out[rel] = "link" if p.is_symlink() else hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
        return out

    def write(self, name: str, data: str | bytes) -> Path:
        p = self.inputs / name
        if p.is_symlink() or p.exists():
            p.unlink()
        p.write_bytes(data.encode() if isinstance(data, str) else data)
        return p

    def remove(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)


def refused(box: Sandbox, args: list[str], file: str | None, key: str | None) -> str:
    """Run the command; assert exit 2, one line naming file and key, outputs untouched."""
    before = box.snapshot()
    code, _, err = cli(*args)
    assert code == 2, (code, err)
    line = one_error_line(err)
    if file is not None:
        assert file in line, (file, line)
    if key is not None:
        assert f"key '{key}'" in line, (key, line)
    assert box.snapshot() == before
    return line


# TOML text of values ---------------------------------------------------------------

def toml_float(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


NON_FINITE = st.sampled_from(["nan", "+nan", "-nan", "inf", "+inf", "-inf", "1e400", "-1e999"])
STRINGS = st.text(alphabet=st.characters(exclude_categories=("Cs", "Cc")), max_size=30).map(lambda s: json.dumps(s, ensure_ascii=False))
WRONG_TYPES = st.one_of(
    STRINGS,
    st.sampled_from(["true", "false", "1979-05-27", "07:32:00", "1979-05-27T07:32:00Z", "{}", "{ x = 1 }", '["a"]', "[[1], [2]]"]),
)
NUMBER_LISTS = st.lists(st.floats(-10, 10, allow_nan=False).map(toml_float), max_size=8).map(lambda xs: "[" + ", ".join(xs) + "]")
NOT_A_NUMBER = st.one_of(WRONG_TYPES, NUMBER_LISTS)


def floats_outside(lo: float, hi: float, *, zero_ok: bool = False) -> st.SearchStrategy[str]:
    """Finite numbers of either sign, floats and integers, whose magnitude is above hi
    or below lo; 0 is among them unless zero_ok."""
    big = st.floats(min_value=hi, exclude_min=True, allow_infinity=False)
    small = st.floats(min_value=0.0, max_value=lo, exclude_min=True, exclude_max=True) if lo > 0 else st.nothing()
    mags = st.one_of(big, small, *(() if zero_ok else (st.just(0.0),)))
    signed = st.tuples(mags, st.booleans()).map(lambda t: -t[0] if t[1] else t[0])
    ints = st.integers(min_value=int(hi) + 1, max_value=10**1000)
    return st.one_of(signed.map(toml_float), ints.map(str), ints.map(lambda i: str(-i)))


def negatives() -> st.SearchStrategy[str]:
    return st.one_of(
        st.floats(max_value=-5e-324, allow_infinity=False, allow_nan=False).map(toml_float),
        st.integers(max_value=-1).map(str),
    )


def bad_vector(n: int, element: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    good = st.floats(1.0, 10.0).map(toml_float)
    wrong_length = st.lists(good, max_size=12).filter(lambda xs: len(xs) != n).map(lambda xs: "[" + ", ".join(xs) + "]")
    one_bad = st.tuples(st.lists(good, min_size=n - 1, max_size=n - 1), element, st.integers(0, n - 1)).map(
        lambda t: "[" + ", ".join(t[0][: t[2]] + [t[1]] + t[0][t[2]:]) + "]"
    )
    return st.one_of(wrong_length, one_bad, WRONG_TYPES, st.floats(1, 10).map(toml_float))


def table1_with(key: str, value: str | None, extra: str = "") -> str:
    lines = []
    for ln in default_params_path().read_text().splitlines():
        if ln.split("=")[0].strip() == key:
            if value is not None:
                lines.append(f"{key} = {value}")
        else:
            lines.append(ln)
    return "\n".join(lines) + "\n" + extra


def bad_parameter(key: str) -> st.SearchStrategy[str]:
    box_bad = floats_outside(1e-12, 1e12, zero_ok=(key == "a"))
    if key == "a":
        return st.one_of(box_bad, NON_FINITE, NOT_A_NUMBER)
    return st.one_of(box_bad, negatives(), st.just("0"), st.just("-0.0"), NON_FINITE, NOT_A_NUMBER)
