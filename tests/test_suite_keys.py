"""A raw sensor suite states every number: a missing key is an error naming the file and the key,
never a silent 0 (a perfect gyro, instant fixes, or no heading fix at all). counts_per_rev has one
rule (sensors.suite.counts_per_rev) in a sensors TOML and in a sweep's [vary.sensors.encoders]."""
from __future__ import annotations

import re

import pytest

from _badinput import cli, one_error_line
from test_sweep_limits import refused, spec_file
from wmr_codegen.sensors.suite import data_path

LAB = data_path("lab").read_text()
DEFAULTED = [("gyro", "bias"), ("gyro", "bias_walk"), ("fixes", "heading_sigma"), ("fixes", "latency"), ("fixes", "dropout")]


def lab_with(tmp_path, **lines: str | None):
    """lab.toml with some keys' lines replaced (None removes the line)."""
    text = LAB
    for key, value in lines.items():
        new = "" if value is None else f"{key} = {value}"
        text, n = re.subn(rf"^{key} = .*$", new, text, flags=re.M)
        assert n == 1, key
    f = tmp_path / "suite.toml"
    f.write_text(text)
    return f


@pytest.mark.parametrize("table, key", DEFAULTED)
def test_a_missing_suite_key_is_refused_by_name(tmp_path, table, key):
    f = lab_with(tmp_path, **{key: None})
    out = tmp_path / "run"
    code, _, err = cli("simulate", "--sensors", str(f), "--duration", "0.01", "--no-plots", "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and f"{f}: key '{table}.{key}': missing" in line, line
    assert not out.exists()


def test_no_heading_fix_is_said_with_heading_sigma_0(tmp_path):
    from wmr_codegen.sensors.suite import load_suite

    suite = load_suite(lab_with(tmp_path, heading_sigma="0.0"))
    assert suite.fix_heading_sigma == 0 and suite.structure()["heading_fix"] is False


def test_every_key_is_written_in_the_packaged_suites_and_the_help_says_it_is_required():
    from wmr_codegen.sensors.suite import KEYS, load_suite

    for name in ("lab", "field"):
        text = data_path(name).read_text()
        assert "Every key below is required" in text
        for table, keys in KEYS.items():
            for key in keys:
                assert re.search(rf"^{key} = \S+ +# ", text, flags=re.M), (name, key)  # written, with its unit
        load_suite(name)
    for command in ("simulate", "pil"):
        _, out, _ = cli(command, "--help")
        assert "every key of a raw suite is required" in " ".join(out.split()), command


# counts_per_rev: (value, accepted as) -- None: refused with the one reason.
COUNTS = [("4096", 4096), ("4096.0", 4096), ("16777216", 16777216), ("1", 1),
          ("4096.5", None), ("16777217", None), ("0", None), ("true", None), ('"4096"', None), ("1e300", None)]
REASON = "must be a whole number of counts from 1 to 16777216"


@pytest.mark.parametrize("value, expected", COUNTS)
def test_counts_per_rev_in_a_suite(tmp_path, value, expected):
    from wmr_codegen.errors import InputError
    from wmr_codegen.sensors.suite import load_suite

    f = lab_with(tmp_path, counts_per_rev=value)
    if expected is None:
        with pytest.raises(InputError, match=REASON) as err:
            load_suite(f)
        assert err.value.key == "encoders.counts_per_rev"
    else:
        assert load_suite(f).counts_per_rev == expected


@pytest.mark.parametrize("value, expected", COUNTS)
def test_counts_per_rev_in_a_sweep_has_the_suites_rule(tmp_path, value, expected):
    from wmr_codegen.params import PARAMETER_KEYS
    from wmr_codegen.sim.sweep.spec import design, load_spec

    spec = spec_file(tmp_path, f"[vary.sensors.encoders]\ncounts_per_rev = {value}\n", sensors='"lab"')
    if expected is None:
        line = refused(tmp_path, spec, "vary.sensors.encoders.counts_per_rev")
        assert REASON in line, line
    else:
        rows = design(load_spec(spec, param_keys=PARAMETER_KEYS))
        assert set(rows["sensors_encoders_counts_per_rev"]) == {expected}


def test_a_range_of_counts_draws_whole_counts_inside_it(tmp_path):
    from wmr_codegen.params import PARAMETER_KEYS
    from wmr_codegen.sim.sweep.spec import design, load_spec

    spec = spec_file(tmp_path, "[vary.sensors.encoders]\ncounts_per_rev = [1000, 16777216]\n", sensors='"lab"', runs="16")
    counts = design(load_spec(spec, param_keys=PARAMETER_KEYS))["sensors_encoders_counts_per_rev"]
    assert all(c == int(c) and 1000 <= c <= 16777216 for c in counts) and len(set(counts)) > 1
    line = refused(tmp_path, spec_file(tmp_path, "[vary.sensors.encoders]\ncounts_per_rev = [1000, 4096.5]\n", sensors='"lab"'),
                   "vary.sensors.encoders.counts_per_rev")
    assert REASON in line
