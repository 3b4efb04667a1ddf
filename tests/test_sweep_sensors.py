"""A sweep spec's `sensors`: the suite every run of the sweep measures with."""
from __future__ import annotations

import subprocess
import sys

import pytest

from wmr_codegen.errors import InputError
from wmr_codegen.sim.sweep.spec import load_spec

SPEC = """
scenario = "example1"
runs = 4
seed = 3
duration = 1.0
chunk = 2
{sensors}
[[controller]]
name = "smooth"

[vary]
slip_scale = [0.5, 1.5]
tau_max = 30.0
{noise}
[success]
max_abs_e = 0.05
max_abs_tau = 10.0
"""


def _spec(tmp_path, sensors: str = "", noise: str = ""):
    f = tmp_path / "spec.toml"
    f.write_text(SPEC.format(sensors=sensors, noise=noise))
    return f


def test_a_spec_names_its_sensors_and_keeps_its_digest_without_them(tmp_path):
    assert load_spec(_spec(tmp_path, 'sensors = "lab"')).sensors == "lab"
    plain = load_spec(_spec(tmp_path))
    assert plain.sensors is None and "sensors" not in plain.to_json()
    (tmp_path / "mine.toml").write_text('kind = "ideal"\n')
    assert load_spec(_spec(tmp_path, 'sensors = "mine.toml"')).sensors == str((tmp_path / "mine.toml").resolve())


@pytest.mark.parametrize("sensors, noise, key", [
    ("sensors = 3", "", "sensors"),
    ('sensors = "nowhere.toml"', "", "sensors"),
    ('sensors = "lab"', "[vary.noise]\nposition = [0.0, 1e-4]", "vary.noise"),
])
def test_bad_sensors_in_a_spec_name_the_key(tmp_path, sensors, noise, key):
    with pytest.raises(InputError) as err:
        load_spec(_spec(tmp_path, sensors, noise))
    assert err.value.key == key


def test_a_sweep_on_lab_sensors_equals_its_rows_rerun_alone(tmp_path):
    """Each row, rerun through the Python API with the suite and the row's seed, gives its numbers."""
    import pandas as pd

    import wmr_codegen

    out = tmp_path / "sweep"
    proc = subprocess.run([sys.executable, "-m", "wmr_codegen.cli", "sweep", "--spec", str(_spec(tmp_path, 'sensors = "lab"')),
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    df = pd.read_parquet(out / "results.parquet")
    assert len(df) == 4
    for _, row in df.iterrows():
        one = wmr_codegen.simulate("example1", duration=1.0, sensors="lab", seed=int(row["seed"]),
                                   slip_scale=float(row["slip_scale"]), tau_max=30.0)
        # Bit for bit: with quantised encoders the loop is not continuous in its inputs (section 11).
        assert one.summary["steady_state_max_abs_e"] == [row["steady_state_max_abs_e_1"], row["steady_state_max_abs_e_2"]]
        assert one.summary["tau_variation"] == [row["tau_variation_R"], row["tau_variation_L"]]
