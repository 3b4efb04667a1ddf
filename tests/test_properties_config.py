"""Property-based tests of issue 10, family 2: controller configurations.

The sandbox (the `box` fixture), `refused` and the value strategies are in tests/_properties.py."""
from __future__ import annotations

import json

from hypothesis import assume, given
from hypothesis import strategies as st

from _properties import (
    NON_FINITE, NOT_A_NUMBER, NUMBER_LISTS, STRINGS, WRONG_TYPES, bad_vector, floats_outside, negatives, refused, toml_float,
)
from wmr_codegen.controller.config import GUARDS, LAWS, load_config


# Family 2: controller configuration ---------------------------------------------------------

GAINS = ("H", "Gamma_hat_0", "psi", "P", "gamma_hat_0", "kappa", "Q", "centre_span", "v_max")
SECTION = {
    "Lambda": "kinematic", "H": "kinematic", "Gamma_hat_0": "kinematic", "psi": "kinematic",
    "K": "dynamic", "alpha": "dynamic", "P": "dynamic", "gamma_hat_0": "dynamic", "kappa": "dynamic",
    "hidden": "rbf", "input_scale": "rbf", "centre_span": "rbf", "width": "rbf", "Q": "rbf",
    "weight_law_sign": "rbf", "W0_low": "rbf", "W0_high": "rbf", "seed": "rbf",
    "singularity": "guard", "mu": "guard", "v_max": "guard",
}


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
