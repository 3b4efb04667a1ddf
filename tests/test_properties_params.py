"""Property-based tests of issue 10, family 1: parameter tables.

The sandbox (the `box` fixture), `refused` and the value strategies are in tests/_properties.py."""
from __future__ import annotations

import numpy as np
from hypothesis import assume, given
from hypothesis import strategies as st

from _badinput import textbook_M_float
from _properties import NON_FINITE, NOT_A_NUMBER, bad_parameter, floats_outside, negatives, refused, table1_with, toml_float
from wmr_codegen.errors import InputError
from wmr_codegen.params import MAX_CONDITION, PARAMETER_KEYS, check_inertia, load_params


# Family 1: parameters ------------------------------------------------------------------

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

    Mv = textbook_M_float(values)
    try:
        check_inertia(values, str(f), textbook_M_float)
    except InputError as exc:
        assert exc.key in PARAMETER_KEYS and "M of (5)" in exc.reason
        ok = np.all(np.isfinite(Mv)) and (lambda e: e[0] > 0 and e[-1] / e[0] <= MAX_CONDITION)(np.linalg.eigvalsh(Mv))
        assert not ok
    else:
        eig = np.linalg.eigvalsh(Mv)
        assert np.all(np.isfinite(Mv)) and eig[0] > 0 and eig[-1] / eig[0] <= MAX_CONDITION
