"""Property-based tests of issue 10, family 4: command-line values.

The sandbox (the `box` fixture), `refused` and the value strategies are in tests/_properties.py."""
from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from _properties import NON_FINITE, negatives, refused, toml_float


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
