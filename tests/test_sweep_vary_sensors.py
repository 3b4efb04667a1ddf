"""A sweep spec's [vary.sensors]: a raw suite's run-time numbers drawn per run (issue 14)."""
from __future__ import annotations

import dataclasses
import re
import subprocess
import sys

import numpy as np
import pytest

import wmr_codegen
from wmr_codegen.controller.config import data_path
from wmr_codegen.errors import InputError
from wmr_codegen.sensors.suite import data_path as suite_path
from wmr_codegen.sensors.suite import load_suite
from wmr_codegen.sim.sweep.spec import design, load_spec

SPEC = """
scenario = "example1"
runs = {runs}
seed = 3
duration = 1.0
chunk = {chunk}
{sensors}
[[controller]]
name = "smooth"

[vary]
slip_scale = [0.5, 1.5]
tau_max = 30.0
{vary}
[success]
max_abs_e = 0.05
max_abs_tau = 10.0
"""

VARIED = """[vary.sensors.fixes]
position_sigma = [1e-5, 2e-4]
[vary.sensors.encoders]
counts_per_rev = [4096, 65536]
[vary.sensors.gyro]
bias = [0.0, 8.7e-3]
"""


def _spec(tmp_path, vary: str = "", sensors: str = 'sensors = "lab"', runs: int = 4, chunk: int = 2, name: str = "spec.toml"):
    f = tmp_path / name
    f.write_text(SPEC.format(sensors=sensors, vary=vary, runs=runs, chunk=chunk))
    return f


def _suite_file(tmp_path, row) -> str:
    """lab.toml with the row's values written in by hand (not by the code under test)."""
    text = suite_path("lab").read_text()
    for key, col in (("position_sigma", "sensors_fixes_position_sigma"), ("bias", "sensors_gyro_bias")):
        text, n = re.subn(rf"^{key} = \S+", f"{key} = {float(row[col])!r}", text, flags=re.M)
        assert n == 1
    text, n = re.subn(r"^counts_per_rev = \S+", f"counts_per_rev = {int(row['sensors_encoders_counts_per_rev'])}", text, flags=re.M)
    assert n == 1
    path = tmp_path / f"lab-row-{int(row['run_id'])}.toml"
    path.write_text(text)
    return str(path)


def _figures(summary_or_row, row: bool = False):
    if row:
        r = summary_or_row
        return ([r["steady_state_max_abs_e_1"], r["steady_state_max_abs_e_2"]], [r["tau_variation_R"], r["tau_variation_L"]],
                [r["steady_state_peak_abs_tau_R"], r["steady_state_peak_abs_tau_L"]])
    s = summary_or_row
    return s["steady_state_max_abs_e"], s["tau_variation"], s["steady_state_peak_abs_tau"]


def test_varied_sensors_are_design_columns_and_each_row_is_simulate_with_that_suite_file(tmp_path):
    import pandas as pd

    spec_file = _spec(tmp_path, VARIED)
    spec = load_spec(spec_file)
    out = tmp_path / "sweep"
    df = wmr_codegen.sweep(spec_file, out, threads=2, progress=False)
    cols = design(spec)
    for c in ("sensors_fixes_position_sigma", "sensors_encoders_counts_per_rev", "sensors_gyro_bias"):
        assert df.sort_values("point")[c].tolist() == cols[c].tolist()  # the design's values, in the results
        assert df[c].nunique() == len(df)  # and drawn, not fixed
    assert 1e-5 <= df["sensors_fixes_position_sigma"].min() and df["sensors_fixes_position_sigma"].max() <= 2e-4
    counts = df["sensors_encoders_counts_per_rev"]
    assert (counts == np.rint(counts)).all() and 4096 <= counts.min() and counts.max() <= 65536  # whole counts
    differs = 0
    for _, row in df.head(2).iterrows():
        kw = dict(duration=1.0, seed=int(row["seed"]), slip_scale=float(row["slip_scale"]), tau_max=30.0)
        one = wmr_codegen.simulate("example1", sensors=_suite_file(tmp_path, row), **kw)
        # Bit for bit, as a row on the spec's own suite (tests/test_sweep_sensors.py).
        assert _figures(one.summary) == _figures(row, row=True)
        differs += _figures(wmr_codegen.simulate("example1", sensors="lab", **kw).summary) != _figures(row, row=True)
        # report.md's rerun of the row names a sensors file with the same numbers.
        mine = load_suite(out / "worst" / f"run-{int(row['run_id'])}-sensors.toml")
        assert dataclasses.replace(mine, name="", source="") == dataclasses.replace(load_suite(_suite_file(tmp_path, row)), name="", source="")
        assert f"run-{int(row['run_id'])}-sensors.toml" in (out / "report.md").read_text()
    assert differs == 2  # the varied numbers reach the loop: plain lab sensors give other figures
    assert pd.read_parquet(out / "results.parquet")["sensors_fixes_position_sigma"].tolist() == df["sensors_fixes_position_sigma"].tolist()


def test_one_thread_and_two_give_the_same_rows(tmp_path):
    spec_file = _spec(tmp_path, VARIED, runs=8, chunk=8)
    one = wmr_codegen.sweep(spec_file, None, threads=1, progress=False)
    two = wmr_codegen.sweep(spec_file, None, threads=2, progress=False)
    drop = [c for c in one.columns if "wall" in c]
    assert one.drop(columns=drop).equals(two.drop(columns=drop))


def test_a_fixed_value_equal_to_the_suites_gives_the_suites_results(tmp_path):
    """A spec without [vary.sensors] runs on the suite as it is; fixing a value at the suite's own changes nothing."""
    plain = wmr_codegen.sweep(_spec(tmp_path, name="plain.toml"), None, threads=2, progress=False)
    fixed = wmr_codegen.sweep(_spec(tmp_path, "[vary.sensors.fixes]\nposition_sigma = 2.0e-4\n", name="fixed.toml"), None,
                              threads=2, progress=False)
    assert not [c for c in plain.columns if c.startswith("sensors_")]
    assert (fixed["sensors_fixes_position_sigma"] == 2.0e-4).all()
    figures = [c for c in plain.columns if c.startswith(("steady_state", "tau_variation", "rms_e"))]
    assert figures and plain[figures].equals(fixed[figures])


def test_a_spec_without_vary_sensors_keeps_its_digest(tmp_path):
    """The spec's JSON (whose SHA-256 is the digest --resume checks) is what it was before [vary.sensors]."""
    spec = load_spec(_spec(tmp_path, "[vary.params]\nm_c = [0.7, 1.3]\n"))
    assert spec.to_json() == {
        "name": "spec", "scenario": "example1", "runs": 4, "seed": 3,
        "controllers": [{"name": "smooth", "config": str(data_path("controller_smooth.toml").resolve()), "law": None}],
        "factors": {"m_c_factor": [0.7, 1.3], "slip_scale": [0.5, 1.5], "tau_max": 30.0},
        "success": {"max_abs_e": 0.05, "max_abs_tau": 10.0}, "model": None, "duration": 1.0, "rate": 1000.0, "chunk": 2,
        "sensors": "lab"}
    varied = load_spec(_spec(tmp_path, VARIED, name="varied.toml"))
    assert varied.digest() != spec.digest() and "sensors_fixes_position_sigma" in varied.to_json()["factors"]


@pytest.mark.parametrize("sensors, vary, key", [
    ('sensors = "lab"', "[vary.sensors.fixes]\nlatency = [0.005, 0.01]", "vary.sensors.fixes.latency"),
    ('sensors = "lab"', "[vary.sensors.fixes]\nlatency = 0.007", "vary.sensors.fixes.latency"),
    ('sensors = "lab"', "[vary.sensors.fixes]\nheading_sigma = [0.0, 2e-3]", "vary.sensors.fixes.heading_sigma"),
    ('sensors = "field"', "[vary.sensors.fixes]\nheading_sigma = [1e-4, 2e-3]", "vary.sensors.fixes.heading_sigma"),
    ('sensors = "field"', "[vary.sensors.fixes]\nheading_sigma = 0.0", "vary.sensors.fixes.heading_sigma"),
    ("", "[vary.sensors.fixes]\nposition_sigma = [1e-5, 2e-4]", "vary.sensors"),
    ('sensors = "ideal"', "[vary.sensors.gyro]\nbias = 0.01", "vary.sensors"),
    ('sensors = "lab"', "[vary.sensors.encoders]\ncounts_per_rev = [0, 4096]", "vary.sensors.encoders.counts_per_rev"),
    ('sensors = "lab"', "[vary.sensors.encoders]\ncounts_per_rev = [4096, 1e9]", "vary.sensors.encoders.counts_per_rev"),
    ('sensors = "lab"', "[vary.sensors.fixes]\ndropout = [0.0, 1.0]", "vary.sensors.fixes.dropout"),
    ('sensors = "lab"', "[vary.sensors.fixes]\nrate = [0.0, 200.0]", "vary.sensors.fixes.rate"),
    ('sensors = "lab"', "[vary.sensors.fixes]\nposition_sigma = [-1e-5, 2e-4]", "vary.sensors.fixes.position_sigma"),
    ('sensors = "lab"', "[vary.sensors.gyro]\nnoise_density = {normal = [1e-4, 1e-5]}", "vary.sensors.gyro.noise_density"),
    ('sensors = "lab"', "[vary.sensors.gyro]\nbias = {normal = [0.0, 200.0]}", "vary.sensors.gyro.bias"),
    ('sensors = "lab"', "[vary.sensors.gyro]\nscale = 1.0", "vary.sensors.gyro.scale"),
    ('sensors = "lab"', "[vary.sensors.imu]\nx = 1.0", "vary.sensors.imu"),
    ('sensors = "lab"', "[vary.sensors]\nfixes = 3", "vary.sensors.fixes"),
])
def test_refused_sensor_keys_name_the_key(tmp_path, sensors, vary, key):
    with pytest.raises(InputError) as err:
        load_spec(_spec(tmp_path, vary, sensors=sensors))
    assert err.value.key == key


def test_the_cli_refuses_a_varied_latency_in_one_line(tmp_path):
    spec = _spec(tmp_path, "[vary.sensors.fixes]\nlatency = [0.005, 0.01]")
    proc = subprocess.run([sys.executable, "-m", "wmr_codegen.cli", "sweep", "--spec", str(spec), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and not (tmp_path / "o").exists()
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(spec) in lines[0] and "vary.sensors.fixes.latency" in lines[0] and "compiled" in lines[0]


def test_a_gyro_bias_may_be_negative_or_gaussian(tmp_path):
    spec = load_spec(_spec(tmp_path, "[vary.sensors.gyro]\nbias = {normal = [0.0, 1e-3]}\n"))
    assert spec.factors["sensors_gyro_bias"].kind == "normal"
    assert load_spec(_spec(tmp_path, "[vary.sensors.gyro]\nbias = [-8.7e-3, 0.0]\n")).factors["sensors_gyro_bias"].a == -8.7e-3


def test_a_suite_with_values_rounds_the_counts_and_keeps_what_is_compiled_in():
    lab = load_suite("lab")
    assert lab.with_values({"counts_per_rev": 4096.5}).counts_per_rev == 4096  # numpy's rint: half to even
    assert lab.with_values({"counts_per_rev": 4097.5}).counts_per_rev == 4098
    with pytest.raises(ValueError):
        lab.with_values({"fix_heading_sigma": 0.0})  # would drop the heading fixes the loop compiles in
