"""Property-based tests of issue 10, family 3: scenarios.

The sandbox (the `box` fixture), `refused` and the value strategies are in tests/_properties.py."""
from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from _properties import (
    NON_FINITE, NOT_A_NUMBER, NUMBER_LISTS, STRINGS, WRONG_TYPES, bad_vector, floats_outside, negatives, refused, toml_float,
)
from wmr_codegen.sim.scenario import load_scenario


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
