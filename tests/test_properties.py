"""Property-based tests (hypothesis) of issue 10: whatever garbage goes in, one line comes out.

For the three TOML families (parameters, controller configuration, scenario) and
for the command-line values, bad values, types, shapes, sizes, nesting,
encodings and paths must all end in exit status 2 with one line on stderr that
names the file (and the key, where there is one), no traceback, and nothing
written or changed. Everything fails before the 2 s derivation, so each example
takes milliseconds. The default run takes the "default" profile (200 examples
a test); HYPOTHESIS_PROFILE=slow runs thousands (see tests/conftest.py).
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from wmr_codegen.cli import main
from wmr_codegen.controller.config import GUARDS, LAWS, load_config
from wmr_codegen.errors import InputError
from wmr_codegen.params import MAX_CONDITION, PARAMETER_KEYS, check_inertia, default_params_path, load_params
from wmr_codegen.sim.scenario import load_scenario
from wmr_codegen.tomlio import MAX_NESTING

MAX_LINE = 700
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


@pytest.fixture(scope="module")
def box():
    b = Sandbox()
    yield b
    shutil.rmtree(b.root, ignore_errors=True)


def cli(*args: str) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exc:
            code = exc.code
    return code, err.getvalue()


def refused(box: Sandbox, args: list[str], file: str | None, key: str | None) -> str:
    """Run the command; assert exit 2, one line naming file and key, outputs untouched."""
    before = box.snapshot()
    code, err = cli(*args)
    lines = err.strip("\n").split("\n")
    assert code == 2, (code, err)
    assert len(lines) == 1 and lines[0].startswith("wmr-codegen: error: "), err
    assert "Traceback" not in err and len(lines[0]) <= MAX_LINE, err
    if file is not None:
        assert file in lines[0], (file, lines[0])
    if key is not None:
        assert f"key '{key}'" in lines[0], (key, lines[0])
    assert box.snapshot() == before
    return lines[0]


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


# Family 1: parameters ------------------------------------------------------------------

def bad_parameter(key: str) -> st.SearchStrategy[str]:
    box_bad = floats_outside(1e-12, 1e12, zero_ok=(key == "a"))
    if key == "a":
        return st.one_of(box_bad, NON_FINITE, NOT_A_NUMBER)
    return st.one_of(box_bad, negatives(), st.just("0"), st.just("-0.0"), NON_FINITE, NOT_A_NUMBER)


def table1_with(key: str, value: str | None, extra: str = "") -> str:
    lines = []
    for ln in default_params_path().read_text().splitlines():
        if ln.split("=")[0].strip() == key:
            if value is not None:
                lines.append(f"{key} = {value}")
        else:
            lines.append(ln)
    return "\n".join(lines) + "\n" + extra


@given(data=st.data())
def test_bad_parameter_values_and_types(box, data):
    key = data.draw(st.sampled_from(PARAMETER_KEYS))
    value = data.draw(bad_parameter(key))
    f = box.write("params.toml", table1_with(key, value))
    refused(box, ["generate", "--params", str(f), "--out", str(box.outs / "generate")], str(f), key)


@given(key=st.sampled_from(PARAMETER_KEYS), unknown=st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,20}", fullmatch=True))
def test_missing_and_unknown_parameter_keys(box, key, unknown):
    assume(unknown not in PARAMETER_KEYS)
    f = box.write("params.toml", table1_with(key, None))
    refused(box, ["generate", "--params", str(f), "--out", str(box.outs / "generate")], str(f), key)
    f = box.write("params.toml", table1_with("m_c", "30.0", extra=f"{unknown} = 1\n"))
    refused(box, ["generate", "--params", str(f), "--out", str(box.outs / "generate")], str(f), unknown)


@given(values=st.fixed_dictionaries({
    k: (st.floats(-1e12, 1e12, allow_nan=False) if k == "a" else st.floats(1e-12, 1e12)) for k in PARAMETER_KEYS
}))
def test_parameters_in_the_box_load_and_M_is_accepted_only_if_well_conditioned(box, values):
    """The other side: in-range numbers load unchanged; check_inertia (on the textbook
    closed form of M, no derivation) accepts exactly the sets with a finite PD M of
    condition number <= MAX_CONDITION, and otherwise names a key."""
    assume(values["a"] == 0 or abs(values["a"]) >= 1e-12)
    f = box.write("params.toml", "".join(f"{k} = {toml_float(v)}\n" for k, v in values.items()))
    assert load_params(f) == values

    def M(p):
        with np.errstate(all="ignore"):
            m = p["m_c"] + 2 * p["m_w"]
            inertia = p["I_c"] + p["m_c"] * p["a"] ** 2 + 2 * p["m_w"] * p["b"] ** 2 + 2 * p["I_D"]
            r2, b2 = np.float64(p["r"]) ** 2, np.float64(p["b"]) ** 2
            m11 = r2 * (m * b2 + inertia) / (4 * b2) + p["I_w"]
            m12 = r2 * (m * b2 - inertia) / (4 * b2)
            return np.array([[m11, m12], [m12, m11]], dtype=float)

    Mv = M(values)
    try:
        check_inertia(values, str(f), M)
    except InputError as exc:
        assert exc.key in PARAMETER_KEYS and "M of (5)" in exc.reason
        ok = np.all(np.isfinite(Mv)) and (lambda e: e[0] > 0 and e[-1] / e[0] <= MAX_CONDITION)(np.linalg.eigvalsh(Mv))
        assert not ok
    else:
        eig = np.linalg.eigvalsh(Mv)
        assert np.all(np.isfinite(Mv)) and eig[0] > 0 and eig[-1] / eig[0] <= MAX_CONDITION


# Family 2: controller configuration ---------------------------------------------------------

GAINS = ("H", "Gamma_hat_0", "psi", "P", "gamma_hat_0", "kappa", "Q", "centre_span", "v_max")
SECTION = {
    "Lambda": "kinematic", "H": "kinematic", "Gamma_hat_0": "kinematic", "psi": "kinematic",
    "K": "dynamic", "alpha": "dynamic", "P": "dynamic", "gamma_hat_0": "dynamic", "kappa": "dynamic",
    "hidden": "rbf", "input_scale": "rbf", "centre_span": "rbf", "width": "rbf", "Q": "rbf",
    "weight_law_sign": "rbf", "W0_low": "rbf", "W0_high": "rbf", "seed": "rbf",
    "singularity": "guard", "mu": "guard", "v_max": "guard",
}


def bad_vector(n: int, element: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    good = st.floats(1.0, 10.0).map(toml_float)
    wrong_length = st.lists(good, max_size=12).filter(lambda xs: len(xs) != n).map(lambda xs: "[" + ", ".join(xs) + "]")
    one_bad = st.tuples(st.lists(good, min_size=n - 1, max_size=n - 1), element, st.integers(0, n - 1)).map(
        lambda t: "[" + ", ".join(t[0][: t[2]] + [t[1]] + t[0][t[2]:]) + "]"
    )
    return st.one_of(wrong_length, one_bad, WRONG_TYPES, st.floats(1, 10).map(toml_float))


def bad_config_value(name: str) -> st.SearchStrategy[str]:
    if name in GAINS:
        return st.one_of(negatives(), floats_outside(0.0, 1e6, zero_ok=True), NON_FINITE, NOT_A_NUMBER)
    if name in ("W0_low", "W0_high"):
        return st.one_of(floats_outside(0.0, 1e6, zero_ok=True), NON_FINITE, NOT_A_NUMBER)
    if name == "alpha":
        return st.one_of(
            st.floats(max_value=0.0, allow_infinity=False).map(toml_float), st.floats(min_value=1.0, allow_infinity=False).map(toml_float),
            st.integers(max_value=0).map(str), st.integers(min_value=1, max_value=10**100).map(str), NON_FINITE, NOT_A_NUMBER,
        )
    if name == "width":
        return st.one_of(floats_outside(1e-6, 1e6), negatives(), NON_FINITE, NOT_A_NUMBER)
    if name == "mu":
        return st.one_of(floats_outside(1e-6, 1e3), negatives(), NON_FINITE, NOT_A_NUMBER)
    if name == "hidden":
        return st.one_of(st.integers(max_value=0).map(str), st.integers(min_value=1001, max_value=10**1000).map(str),
                         st.floats(allow_nan=False, allow_infinity=False).map(toml_float), NON_FINITE, WRONG_TYPES, NUMBER_LISTS)
    if name == "seed":
        return st.one_of(st.integers(max_value=-1).map(str), st.integers(min_value=2**64, max_value=10**1000).map(str),
                         st.floats(allow_nan=False, allow_infinity=False).map(toml_float), WRONG_TYPES, NUMBER_LISTS)
    if name == "weight_law_sign":
        return st.one_of(st.integers().filter(lambda i: i not in (1, -1)).map(str),
                         st.floats(allow_nan=False).filter(lambda x: x not in (1.0, -1.0)).map(toml_float), WRONG_TYPES)
    if name == "singularity":
        return st.one_of(STRINGS.filter(lambda s: json.loads(s) not in GUARDS), NUMBER_LISTS, st.integers().map(str))
    if name in ("Lambda", "K"):
        return bad_vector(2, st.one_of(negatives(), st.just("0"), floats_outside(0.0, 1e6, zero_ok=True), NON_FINITE, WRONG_TYPES))
    if name == "input_scale":
        return bad_vector(6, st.one_of(negatives(), floats_outside(1e-6, 1e6), NON_FINITE, WRONG_TYPES))
    raise AssertionError(name)


@given(data=st.data())
def test_bad_config_values_and_types(box, data):
    name = data.draw(st.sampled_from(sorted(SECTION)))
    value = data.draw(bad_config_value(name))
    section = SECTION[name]
    f = box.write("config.toml", f"[{section}]\n{name} = {value}\n")
    refused(box, ["generate", "--config", str(f), "--out", str(box.outs / "generate")], str(f), f"{section}.{name}")


@given(ends=st.lists(st.floats(-1e6, 1e6), min_size=2, max_size=2, unique=True))
def test_config_W0_interval_reversed(box, ends):
    high, low = sorted(ends)
    assume(high < low)
    f = box.write("config.toml", f"[rbf]\nW0_low = {toml_float(low)}\nW0_high = {toml_float(high)}\n")
    refused(box, ["generate", "--config", str(f), "--out", str(box.outs / "generate")], str(f), "rbf.W0_high")


@given(
    law=st.one_of(STRINGS.filter(lambda s: json.loads(s) not in LAWS), st.integers().map(str), NUMBER_LISTS),
    section_value=st.one_of(st.integers().map(str), STRINGS, NUMBER_LISTS, st.just("true")),
    section=st.sampled_from(["kinematic", "dynamic", "rbf", "guard"]),
    unknown=st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,20}", fullmatch=True),
)
def test_config_law_sections_and_unknown_keys(box, law, section_value, section, unknown):
    out = str(box.outs / "generate")
    f = box.write("config.toml", f"law = {law}\n")
    refused(box, ["generate", "--config", str(f), "--out", out], str(f), "law")
    f = box.write("config.toml", f"{section} = {section_value}\n")
    refused(box, ["generate", "--config", str(f), "--out", out], str(f), section)
    assume(unknown not in SECTION and unknown not in ("law", "kinematic", "dynamic", "rbf", "guard"))
    f = box.write("config.toml", f"[{section}]\n{unknown} = 1\n")
    refused(box, ["generate", "--config", str(f), "--out", out], str(f), f"{section}.{unknown}")
    f = box.write("config.toml", f"{unknown} = 1\n")
    refused(box, ["generate", "--config", str(f), "--out", out], str(f), unknown)


@given(values=st.fixed_dictionaries({
    "H": st.floats(0, 1e6), "Q": st.floats(0, 1e6), "width": st.floats(1e-6, 1e6), "mu": st.floats(1e-6, 1e3),
    "hidden": st.integers(1, 1000), "seed": st.integers(0, 2**64 - 1), "W0_low": st.floats(-1e6, 0), "W0_high": st.floats(0, 1e6),
}))
def test_config_values_in_range_are_accepted(box, values):
    sec = {k: SECTION[k] for k in values}
    text = "".join(
        f"[{s}]\n" + "".join(f"{k} = {v if isinstance(v, int) else toml_float(v)}\n" for k, v in values.items() if sec[k] == s)
        for s in dict.fromkeys(sec.values())
    )
    cfg = load_config(box.write("config.toml", text))
    assert all(getattr(cfg, k) == v for k, v in values.items())


# Family 3: scenario -----------------------------------------------------------------------

def scenario_doc() -> dict:
    """example1 as a document of TOML source text, to mutate and dump."""
    return {
        "duration": "40.0", "steady_state_from": "20.0", "initial_pose": "[0.0, 0.0, 0.0]", "initial_wheel_speeds": "[0.0, 0.0]",
        "target": {"x": {"offset": "4.0", "rate": "0.4"}, "y": {"offset": "-0.5", "rate": "0.3"}},
        "slip": {"gamma_R": {"sin": "1.0", "omega": "1.0"}, "gamma_L": {"cos": "1.5", "omega": "0.75"}, "eta": {"offset": "0.5"}},
        "plant": {"tau_max": "0.0", "tau_dist": "[0.0, 0.0]"},
    }


def dump(doc: dict, prefix: str = "") -> str:
    out = [f"{k} = {v}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            out.append(f"[{prefix}{k}]")
            out.append(dump(v, f"{prefix}{k}."))
    return "\n".join(out) + "\n"


def test_scenario_dump_round_trips(box):
    f = box.write("scenario.toml", dump(scenario_doc()))
    assert load_scenario(f).replace(source="", name="example1") == load_scenario("example1").replace(source="")


SIGNAL_PATHS = [(a, b) for a in ("target",) for b in ("x", "y")] + [("slip", b) for b in ("gamma_R", "gamma_L", "eta")]
NOT_A_TABLE = st.one_of(st.integers().map(str), STRINGS, NUMBER_LISTS, st.sampled_from(["true", "1979-05-27"]))


def bad_pair(n: int) -> st.SearchStrategy[str]:
    return bad_vector(n, st.one_of(floats_outside(0.0, 1e6, zero_ok=True), NON_FINITE, WRONG_TYPES))


@given(data=st.data())
def test_bad_scenarios(box, data):
    doc = scenario_doc()
    case = data.draw(st.sampled_from([
        "duration", "duration-samples", "steady_state_from", "initial_pose", "initial_wheel_speeds", "signal-value",
        "signal-not-table", "signal-unknown", "group-not-table", "plant-not-table", "tau_max", "tau_dist", "missing", "unknown",
    ]))
    if case == "duration":
        doc.pop("steady_state_from")
        doc["duration"], key = data.draw(st.one_of(negatives(), st.just("0"), NON_FINITE, NOT_A_NUMBER)), "duration"
    elif case == "duration-samples":  # fine as a number, but no sample or too many at 1 kHz
        doc.pop("steady_state_from")
        d = data.draw(st.one_of(st.floats(1e-300, 4.9e-4), st.floats(1.1e4, 1e308)))
        doc["duration"], key = toml_float(d), "duration"
    elif case == "steady_state_from":
        doc["steady_state_from"], key = data.draw(st.one_of(negatives(), st.floats(40.0, 1e308).map(toml_float), NON_FINITE, NOT_A_NUMBER)), "steady_state_from"
    elif case in ("initial_pose", "initial_wheel_speeds"):
        doc[case], key = data.draw(bad_pair(3 if case == "initial_pose" else 2)), case
    elif case.startswith("signal"):
        group, sig = data.draw(st.sampled_from(SIGNAL_PATHS))
        if case == "signal-value":
            field = data.draw(st.sampled_from(["offset", "rate", "cos", "sin", "omega"]))
            doc[group][sig][field] = data.draw(st.one_of(floats_outside(0.0, 1e6, zero_ok=True), NON_FINITE, NOT_A_NUMBER))
            key = f"{group}.{sig}.{field}"
        elif case == "signal-not-table":
            doc[group][sig], key = data.draw(NOT_A_TABLE), f"{group}.{sig}"
        else:
            name = data.draw(st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,12}", fullmatch=True).filter(lambda s: s not in ("offset", "rate", "cos", "sin", "omega")))
            doc[group][sig][name], key = "1.0", f"{group}.{sig}.{name}"
    elif case == "group-not-table":
        group = data.draw(st.sampled_from(["target", "slip"]))
        doc[group], key = data.draw(NOT_A_TABLE), group
    elif case == "plant-not-table":
        doc["plant"], key = data.draw(NOT_A_TABLE), "plant"
    elif case == "tau_max":
        doc["plant"]["tau_max"], key = data.draw(st.one_of(negatives(), floats_outside(0.0, 1e6, zero_ok=True), NON_FINITE, NOT_A_NUMBER)), "plant.tau_max"
    elif case == "tau_dist":
        doc["plant"]["tau_dist"], key = data.draw(bad_pair(2)), "plant.tau_dist"
    elif case == "missing":
        key = data.draw(st.sampled_from(["duration", "initial_pose", "target", "slip"]))
        doc.pop(key)
    else:
        key = data.draw(st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,12}", fullmatch=True).filter(lambda s: s not in scenario_doc()))
        doc[key] = "1"
    f = box.write("scenario.toml", dump(doc))
    refused(box, ["simulate", "--scenario", str(f), "--out", str(box.outs / "simulate")], str(f), key)


# Family 4: command-line values --------------------------------------------------------------

def _not_a_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return True
    return False


@given(data=st.data())
def test_bad_command_line_values(box, data):
    option = data.draw(st.sampled_from(["--rate", "--duration", "--tau-max"]))
    texts = [
        st.text(max_size=12).filter(lambda s: _not_a_float(s) and "\x00" not in s),
        NON_FINITE,
        negatives().filter(lambda s: not _not_a_float(s)),
    ]
    if option == "--rate":  # 40 s of example1: < 1 sample below 1/80 Hz, > 1e7 above 2.5e5 Hz
        texts += [st.just("0"), st.floats(1e-300, 0.012).map(toml_float), st.floats(2.6e5, 1e308).map(toml_float)]
    if option == "--duration":
        texts += [st.just("0"), st.floats(1e-300, 4.9e-4).map(toml_float), st.floats(1.1e4, 1e308).map(toml_float)]
    value = data.draw(st.one_of(*texts))
    refused(box, ["simulate", option, value, "--out", str(box.outs / "simulate")], "command line", option)


# Family 5: encodings, nesting and sizes, for each of the three file kinds ------------------------

FILE_ARGS = {
    "params": lambda f, box: ["generate", "--params", str(f), "--out", str(box.outs / "generate")],
    "config": lambda f, box: ["generate", "--config", str(f), "--out", str(box.outs / "generate")],
    "scenario": lambda f, box: ["simulate", "--scenario", str(f), "--out", str(box.outs / "simulate")],
}
GOOD_TEXT = {"params": default_params_path().read_text(), "config": "[rbf]\nhidden = 20\n", "scenario": EXAMPLE1}


@given(kind=st.sampled_from(sorted(FILE_ARGS)), data=st.binary(max_size=400))
def test_random_bytes(box, kind, data):
    assume(not data.startswith(b"\xef\xbb\xbf"))
    f = box.write(f"{kind}.toml", data)
    if kind == "config":  # an empty or comment-only config is valid: every key has a default
        try:
            load_config(f)
            return
        except InputError:
            pass
    refused(box, FILE_ARGS[kind](f, box), str(f), None)


@given(
    kind=st.sampled_from(sorted(FILE_ARGS)),
    encoding=st.sampled_from(["utf-16", "utf-16-le", "utf-16-be", "utf-32", "cp1252", "latin-1"]),
    junk=st.text(alphabet="éüßøñ€", min_size=1, max_size=5),
)
def test_other_encodings(box, kind, encoding, junk):
    text = f"# {junk}\n" + GOOD_TEXT[kind]
    raw = text.encode(encoding, errors="replace")
    try:  # UTF-16 of ASCII is valid UTF-8 with NUL bytes, which TOML refuses
        assume(b"\x00" in raw or raw.decode("utf-8") is None)
    except UnicodeDecodeError:
        pass
    f = box.write(f"{kind}.toml", raw)
    refused(box, FILE_ARGS[kind](f, box), str(f), None)


@given(
    kind=st.sampled_from(sorted(FILE_ARGS)),
    shape=st.sampled_from(["array", "inline", "dotted", "mixed"]),
    depth=st.integers(MAX_NESTING + 1, 3000),
)
def test_deep_nesting(box, kind, shape, depth):
    if shape == "array":
        text = "x = " + "[" * depth + "]" * depth
    elif shape == "inline":
        text = "x = " + "{a = " * depth + "1" + "}" * depth
    elif shape == "dotted":
        text = "[" + ".".join(["t"] * min(depth, 400)) + "]\n"
    else:
        text = "x = " + "[{a = " * (depth // 2 + 1) + "1" + "}]" * (depth // 2 + 1)
    f = box.write(f"{kind}.toml", text)
    line = refused(box, FILE_ARGS[kind](f, box), str(f), None)
    assert "nested more than" in line


@given(kind=st.sampled_from(sorted(FILE_ARGS)), n=st.integers(100, 30000), element=st.sampled_from(["1.0", '"s"', "true", "[1]"]))
def test_huge_arrays_give_a_short_line(box, kind, n, element):
    key = {"params": "m_c", "config": "rbf.Q", "scenario": "initial_pose"}[kind]
    arr = "[" + ", ".join([element] * n) + "]"
    text = {
        "params": table1_with("m_c", arr),
        "config": f"[rbf]\nQ = {arr}\n",
        "scenario": EXAMPLE1.replace("initial_pose = [0.0, 0.0, 0.0]", f"initial_pose = {arr}"),
    }[kind]
    f = box.write(f"{kind}.toml", text)
    refused(box, FILE_ARGS[kind](f, box), str(f), key)


@settings(max_examples=max(5, settings.default.max_examples // 20))
@given(kind=st.sampled_from(sorted(FILE_ARGS)), extra=st.integers(1, 1 << 16))
def test_files_over_the_size_limit(box, kind, extra):
    from wmr_codegen.tomlio import MAX_TOML_BYTES

    text = GOOD_TEXT[kind]
    f = box.write(f"{kind}.toml", text + "#" * (MAX_TOML_BYTES - len(text.encode()) + extra))
    assert "larger than the limit" in refused(box, FILE_ARGS[kind](f, box), str(f), None)


# Family 6: paths ---------------------------------------------------------------------------

@given(kind=st.sampled_from(sorted(FILE_ARGS)), which=st.sampled_from(["missing", "directory", "dev", "fifo", "dangling", "loop"]),
       name=st.from_regex(r"[a-z]{1,20}", fullmatch=True))
def test_input_paths_that_are_not_files(box, kind, which, name):
    p = box.inputs / f"{which}-{name}"
    if p.is_symlink() or p.is_file():
        p.unlink()
    elif p.is_dir():
        p.rmdir()
    elif p.exists():
        os.unlink(p)
    if which == "directory":
        p.mkdir()
    elif which == "dev":
        p = Path(["/dev/zero", "/dev/null", "/dev/urandom", "/dev/full"][len(name) % 4])
    elif which == "fifo":
        os.mkfifo(p)
    elif which == "dangling":
        os.symlink(box.inputs / "nowhere", p)
    elif which == "loop":
        os.symlink(p, p)
    refused(box, FILE_ARGS[kind](p, box), str(p), None)


@given(
    command=st.sampled_from(["generate", "simulate", "reproduce"]),
    which=st.sampled_from(["file-parent", "proc", "sys", "long", "dangling", "loop", "dot", "other-kind", "foreign", "file"]),
    n=st.integers(242, 400),
    name=st.from_regex(r"[a-z]{1,12}", fullmatch=True),
)
def test_output_paths(box, command, which, n, name):
    scratch = box.root / "scratch"
    if scratch.exists():
        shutil.rmtree(scratch)
    scratch.mkdir()
    if which == "file-parent":
        (scratch / "f").write_text("x")
        out, frag = scratch / "f" / name, "not a directory"
    elif which in ("proc", "sys"):
        out, frag = Path(f"/{which}/{name}"), "pseudo-filesystem"
    elif which == "long":
        out, frag = scratch / ("x" * n), "bytes"
    elif which == "dangling":
        os.symlink(scratch / "nowhere", scratch / name)
        out, frag = scratch / name, "dangling"
    elif which == "loop":
        os.symlink(scratch / name, scratch / name)
        out, frag = scratch / name, "symbolic link"
    elif which == "dot":  # run from inside scratch: ".", ".." and "/" are all refused
        (scratch / "here").mkdir()
        out, frag = Path([".", "..", "/"][len(name) % 3]), "current directory"
    elif which == "other-kind":
        kind = {"generate": "simulate", "simulate": "generate", "reproduce": "generate"}[command]
        out, frag = box.outs / kind, "refusing to replace"
    elif which == "foreign":
        (scratch / name).mkdir()
        (scratch / name / "thesis.tex").write_text("precious")
        out, frag = scratch / name, "not a wmr-codegen output"
    else:
        (scratch / name).write_text("precious")
        out, frag = scratch / name, "not a directory"
    before = sorted(p.name for p in scratch.iterdir())
    args = {"generate": ["generate", "--quiet"], "simulate": ["simulate", "--duration", "0.01"], "reproduce": ["reproduce"]}[command]
    cwd = os.getcwd()
    os.chdir(scratch / "here" if which == "dot" else scratch)
    try:
        line = refused(box, [*args, "--out", str(out)], None, None)
    finally:
        os.chdir(cwd)
    assert frag in line, line
    assert sorted(p.name for p in scratch.iterdir()) == before
