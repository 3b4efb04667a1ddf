"""Property-based tests (hypothesis): sweep specs and run-time inputs.

Family 5, sweep specs: wrong types, values out of range, run counts, sample counts, factor
ranges, unknown keys, nesting and sizes all end in exit status 2 with one line that names the
spec file and the key, before anything is written (the sandbox's outputs never change, and no
sweep directory appears). In-range specs load, and every value their design draws lies in its
range with every parameter positive.

Family 6, run-time inputs of `simulate`: --params (values and M), --seed and --noise.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from _properties import (
    NON_FINITE, NOT_A_NUMBER, WRONG_TYPES, bad_parameter, floats_outside, negatives, refused, table1_with, toml_float,
)
from wmr_codegen.errors import InputError
from wmr_codegen.params import MAX_CONDITION, PARAMETER_KEYS, load_params
from wmr_codegen.sim.sweep.checks import MAX_RUNS

# Family 5: sweep specs ---------------------------------------------------------------------

VARY_GROUPS = {"initial_pose": ("x", "y", "theta"), "tau_dist": ("R", "L"), "noise": ("position", "heading", "wheel_speed")}


def spec_doc() -> dict:
    """A small valid spec as TOML source text per key (tables as dicts, the controllers as a list)."""
    return {
        "scenario": '"example1"', "runs": "4", "seed": "1", "duration": "1.0", "rate": "1000.0", "chunk": "2",
        "controller": [{"name": '"p"'}],
        "vary": {"slip_scale": "[0.5, 1.5]", "tau_max": "30.0", "params": {"m_c": "[0.7, 1.3]"},
                 "initial_pose": {"x": "[0.0, 1.0]"}, "tau_dist": {"R": "0.0"}, "noise": {"position": "[0.0, 1e-5]"}},
        "success": {"max_abs_e": "0.05", "max_abs_tau": "30.0"},
    }


def dump_spec(doc: dict) -> str:
    def table(d: dict, prefix: str) -> list[str]:
        out = [f"{k} = {v}" for k, v in d.items() if not isinstance(v, (dict, list))]
        for k, v in d.items():
            if isinstance(v, dict):
                out += [f"[{prefix}{k}]", *table(v, f"{prefix}{k}.")]
            elif isinstance(v, list):
                for item in v:
                    out += [f"[[{prefix}{k}]]", *table(item, f"{prefix}{k}.")]
        return out

    return "\n".join(table(doc, "")) + "\n"


def sweep_refused(box, doc: dict, key: str | None) -> str:
    f = box.write("spec.toml", dump_spec(doc))
    return refused(box, ["sweep", "--spec", str(f), "--no-progress", "--out", str(box.outs / "sweep")], str(f), key)


def test_spec_doc_is_valid(box):
    from wmr_codegen.sim.sweep.spec import load_spec

    spec = load_spec(box.write("spec.toml", dump_spec(spec_doc())), param_keys=PARAMETER_KEYS)
    assert spec.runs == 4 and spec.factors["m_c_factor"].b == 1.3


WHOLE = st.integers(1, 100).map(str)
NOT_WHOLE = st.one_of(st.floats(allow_nan=False, allow_infinity=False).map(toml_float), NON_FINITE, WRONG_TYPES)


@given(data=st.data())
def test_bad_top_level_values_name_the_key(box, data):
    doc = spec_doc()
    key = data.draw(st.sampled_from(["runs", "seed", "chunk", "rate", "duration"]))
    if key == "runs":
        value = data.draw(st.one_of(st.integers(max_value=0).map(str), st.integers(MAX_RUNS + 1, 10**30).map(str), NOT_WHOLE))
    elif key == "seed":
        value = data.draw(st.one_of(st.integers(max_value=-1).map(str), st.integers(2**64, 10**30).map(str), NOT_WHOLE))
    elif key == "chunk":
        value = data.draw(st.one_of(st.integers(max_value=0).map(str), NOT_WHOLE))
    else:  # a number, or a sample count out of 1 ... 1e7 with the other as in spec_doc (1 s, 1 kHz) and as nominal (40 s)
        far = st.one_of(st.floats(1e-300, 0.49e-3 if key == "duration" else 0.012), st.floats(1.01e7 if key == "rate" else 1.01e4, 1e308))
        value = data.draw(st.one_of(negatives(), st.just("0"), NON_FINITE, NOT_A_NUMBER, far.map(toml_float)))
    doc[key] = value
    sweep_refused(box, doc, key)


def bad_factor(key: str) -> st.SearchStrategy[str]:
    """A factor on a parameter that is no number, zero or negative (a may be), too large, a
    reversed or malformed range, or a Gaussian."""
    numbers = st.one_of(NON_FINITE, WRONG_TYPES, floats_outside(0.0, 1e6, zero_ok=True), *(() if key == "a" else (negatives(), st.just("0"))))
    good = st.floats(0.1, 10.0).map(toml_float)
    ranges = st.one_of(
        st.tuples(numbers, good).map(lambda t: f"[{t[0]}, {t[1]}]"),
        st.tuples(good, numbers).map(lambda t: f"[{t[0]}, {t[1]}]"),
        st.tuples(st.floats(1.0, 10.0), st.floats(0.1, 0.99)).map(lambda t: f"[{toml_float(t[0])}, {toml_float(t[1])}]"),
        st.lists(good, max_size=5).filter(lambda xs: len(xs) != 2).map(lambda xs: "[" + ", ".join(xs) + "]"),
    )
    gauss = st.just("{ normal = [1.0, 0.1] }") if key != "a" else st.nothing()
    return st.one_of(numbers, ranges, gauss)


@given(data=st.data())
def test_bad_parameter_factors_name_the_key(box, data):
    doc = spec_doc()
    k = data.draw(st.sampled_from(PARAMETER_KEYS))
    doc["vary"]["params"] = {k: data.draw(bad_factor(k))}
    line = sweep_refused(box, doc, None)
    assert f"key 'vary.params.{k}" in line, line  # the key, or a key of the table given for it


@given(k=st.sampled_from(PARAMETER_KEYS), factor=st.floats(1e-300, 1e-14), ranged=st.booleans())
def test_factors_that_leave_the_parameter_box_name_the_key(box, k, factor, ranged):
    """Table 1's largest value is 30: these factors take every parameter below 1e-12."""
    doc = spec_doc()
    doc["vary"]["params"] = {k: f"[{toml_float(factor)}, 1.0]" if ranged else toml_float(factor)}
    line = sweep_refused(box, doc, f"vary.params.{k}")
    assert "outside" in line, line


@given(data=st.data())
def test_bad_varied_inputs_name_the_key(box, data):
    doc = spec_doc()
    group = data.draw(st.sampled_from([*VARY_GROUPS, "slip_scale", "tau_max"]))
    nonneg = group in ("noise", "tau_max")
    value = data.draw(st.one_of(
        NON_FINITE, WRONG_TYPES, floats_outside(0.0, 1e6, zero_ok=True), *((negatives(),) if nonneg else ()),
        st.tuples(st.floats(-10, 10), st.floats(-10, 10)).filter(lambda t: t[0] > t[1]).map(lambda t: f"[{toml_float(t[0])}, {toml_float(t[1])}]"),
        st.floats(0, 1e6).map(lambda m: f"{{ normal = [{toml_float(m)}, 2e5] }}"),  # reaches beyond 1e6
    ))
    if group in VARY_GROUPS:
        sub = data.draw(st.sampled_from(VARY_GROUPS[group]))
        doc["vary"][group] = {sub: value}
        key = f"vary.{group}.{sub}"
    else:
        doc["vary"][group] = value
        key = f"vary.{group}"
    line = sweep_refused(box, doc, None)
    assert f"key '{key}" in line, line  # the key, or key.normal for a Gaussian


def _two_numbers(text: str) -> bool:
    """Whether a TOML value reads as a list of two finite positive numbers (a valid [e_1, e_2])."""
    import math
    import tomllib

    try:
        v = tomllib.loads(f"x = {text}")["x"]
    except tomllib.TOMLDecodeError:
        return False
    return (isinstance(v, list) and len(v) == 2
            and all(isinstance(e, (int, float)) and not isinstance(e, bool) and math.isfinite(e) and e > 0 for e in v))


@given(data=st.data())
def test_wrong_shapes_unknown_keys_and_nesting_name_the_key(box, data):
    doc = spec_doc()
    name = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,12}", fullmatch=True)
    case = data.draw(st.sampled_from(["unknown-top", "unknown-vary", "unknown-params", "unknown-group", "not-a-table",
                                      "controller-not-tables", "missing", "success", "deep", "long-array"]))
    if case == "unknown-top":
        k = data.draw(name.filter(lambda s: s not in spec_doc() and s not in ("model",)))
        doc[k], key = "1", k
    elif case == "unknown-vary":
        k = data.draw(name.filter(lambda s: s not in spec_doc()["vary"] and s not in VARY_GROUPS))
        doc["vary"][k], key = "1", f"vary.{k}"
    elif case == "unknown-params":
        k = data.draw(name.filter(lambda s: s not in PARAMETER_KEYS))
        doc["vary"]["params"][k], key = "[0.9, 1.1]", f"vary.params.{k}"
    elif case == "unknown-group":
        group = data.draw(st.sampled_from(sorted(VARY_GROUPS)))
        k = data.draw(name.filter(lambda s: s not in VARY_GROUPS[group]))
        doc["vary"][group] = {k: "1.0"}
        key = f"vary.{group}.{k}"
    elif case == "not-a-table":
        group = data.draw(st.sampled_from(sorted(VARY_GROUPS)))
        doc["vary"][group], key = data.draw(st.one_of(st.integers().map(str), st.just('"x"'), st.just("[1, 2]"))), f"vary.{group}"
    elif case == "controller-not-tables":
        doc["controller"], key = data.draw(st.sampled_from(['"p"', "5", "[1, 2]", "[]"])), "controller"
    elif case == "missing":
        key = data.draw(st.sampled_from(["scenario", "runs", "controller"]))
        doc.pop(key)
    elif case == "success":
        k = data.draw(st.sampled_from(["max_abs_e", "max_abs_tau"]))
        if data.draw(st.booleans()):
            doc["success"].pop(k)
        else:
            # max_abs_e may be [e_1, e_2] (one bound per component): a list of two numbers is not wrong there
            wrong = NOT_A_NUMBER.filter(lambda v: k != "max_abs_e" or not _two_numbers(v))
            doc["success"][k] = data.draw(st.one_of(negatives(), st.just("0"), NON_FINITE, wrong))
        key = f"success.{k}"
    elif case == "deep":
        depth = data.draw(st.integers(17, 60))
        doc["vary"]["params"] = {"m_c": "[0.9, 1.1]"}
        f = box.write("spec.toml", dump_spec(doc) + "[" + ".".join(["t"] * depth) + "]\n")
        line = refused(box, ["sweep", "--spec", str(f), "--out", str(box.outs / "sweep")], str(f), None)
        assert "nested more than" in line
        return
    else:
        n = data.draw(st.integers(3, 20000))
        doc["vary"]["slip_scale"], key = "[" + ", ".join(["1.0"] * n) + "]", "vary.slip_scale"
    sweep_refused(box, doc, key)


@given(
    factors=st.dictionaries(
        st.sampled_from(PARAMETER_KEYS),
        st.tuples(st.floats(0.5, 1.0), st.floats(1.0, 1.5)),
        max_size=4,
    ),
    pose=st.tuples(st.floats(-1e3, 1e3), st.floats(0.0, 1e3)),
    runs=st.integers(1, 64),
)
@settings(max_examples=40)
def test_in_range_specs_load_and_their_design_stays_in_its_ranges(box, factors, pose, runs):
    from wmr_codegen.sim.sweep.spec import design, load_spec

    doc = spec_doc()
    doc["runs"] = str(runs)
    doc["vary"]["params"] = {k: f"[{toml_float(lo)}, {toml_float(hi)}]" for k, (lo, hi) in factors.items()}
    lo, span = pose
    doc["vary"]["initial_pose"] = {"x": f"[{toml_float(lo)}, {toml_float(lo + span)}]"}
    spec = load_spec(box.write("spec.toml", dump_spec(doc)), param_keys=PARAMETER_KEYS)
    assert spec.runs == runs
    cols = design(spec)
    nominal = load_params()
    for k, (a, b) in factors.items():
        assert np.all(cols[f"{k}_factor"] >= a) and np.all(cols[f"{k}_factor"] <= b)
        assert k == "a" or np.all(cols[f"{k}_factor"] * nominal[k] > 0)
    assert np.all(cols["initial_pose_x"] >= lo) and np.all(cols["initial_pose_x"] <= lo + span)


# Family 6: run-time inputs of simulate --------------------------------------------------------

@given(data=st.data())
@settings(max_examples=50)  # each example builds the controller before --params is read
def test_bad_plant_parameter_files_name_the_key(box, data):
    key = data.draw(st.sampled_from(PARAMETER_KEYS))
    f = box.write("plant.toml", table1_with(key, data.draw(bad_parameter(key))))
    refused(box, ["simulate", "--params", str(f), "--duration", "0.01", "--no-plots", "--out", str(box.outs / "simulate")], str(f), key)


@given(values=st.fixed_dictionaries({
    k: (st.floats(-1e6, 1e6, allow_nan=False) if k == "a" else st.floats(1e-9, 1e9)) for k in PARAMETER_KEYS
}))
def test_plant_parameters_are_accepted_exactly_when_M_is_well_conditioned(box, values):
    """plant_params (what simulate --params runs) on M as the plant computes it."""
    from wmr_codegen.model import Model
    from wmr_codegen.sim.plant import parametric_functions, plant_params

    assume(values["a"] == 0 or abs(values["a"]) >= 1e-12)
    model = Model.load()
    f = box.write("plant.toml", "".join(f"{k} = {toml_float(v)}\n" for k, v in values.items()))
    fns, keys = parametric_functions(model)
    M = np.array(fns["M"](np.array([values[k] for k in keys])))
    with np.errstate(all="ignore"):
        eig = np.linalg.eigvalsh(M) if np.all(np.isfinite(M)) else np.array([np.nan, np.nan])
    ok = bool(np.all(np.isfinite(eig)) and eig[0] > 0 and eig[-1] / eig[0] <= MAX_CONDITION)
    try:
        assert plant_params(f, model) == values and ok
    except InputError as exc:
        assert not ok and exc.key in PARAMETER_KEYS and "M of (5)" in exc.reason, exc


@given(seed=st.one_of(st.integers(max_value=-1), st.integers(min_value=2**64, max_value=10**40)), noisy=st.booleans())
def test_seeds_out_of_range_are_refused_with_or_without_noise(box, seed, noisy):
    args = ["simulate", "--seed", str(seed), *(["--noise", "1e-3,0,0"] if noisy else []), "--out", str(box.outs / "simulate")]
    refused(box, args, "command line", "--seed")


@given(seed=st.integers(0, 2**64 - 1))
def test_seeds_in_range_are_kept_and_draw_noise(seed):
    from wmr_codegen.sim.compiled import noise_matrix
    from wmr_codegen.sim.limits import seed_option

    assert seed_option(seed, "command line", "--seed") == seed
    assert noise_matrix((1e-3, 0.0, 0.0), seed, 4).shape == (5, 4)


@given(data=st.data())
def test_bad_noise_is_refused(box, data):
    fine = st.floats(0, 1).map(toml_float)
    bad = st.one_of(NON_FINITE, negatives(), st.text(max_size=6).filter(lambda s: "," not in s and s.strip() != "" and _not_float(s)))
    parts = data.draw(st.one_of(
        st.lists(fine, max_size=6).filter(lambda xs: len(xs) != 3),
        st.tuples(st.lists(fine, min_size=2, max_size=2), bad, st.integers(0, 2)).map(lambda t: t[0][: t[2]] + [t[1]] + t[0][t[2]:]),
    ))
    refused(box, ["simulate", f"--noise={','.join(parts)}", "--out", str(box.outs / "simulate")], "command line", "--noise")


def _not_float(s: str) -> bool:
    try:
        return not math.isfinite(float(s)) or float(s) < 0
    except ValueError:
        return True


@pytest.mark.parametrize("pair", ["[1.0, 0.0]", "[0.0, 1.0]", "[1.0, -2.0]"])
def test_a_bad_entry_of_a_per_component_error_bound_names_the_key_the_user_wrote(box, pair):
    """max_abs_e = [e_1, e_2] is kept as max_abs_e and max_abs_e_2; an error names max_abs_e (hypothesis found
    'success.max_abs_e_2', a key the spec does not have)."""
    doc = spec_doc()
    doc["success"]["max_abs_e"] = pair
    line = sweep_refused(box, doc, "success.max_abs_e")
    assert "entry" in line
