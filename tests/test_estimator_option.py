"""An estimator given with the ideal sensors (which run none) is refused, not silently ignored:
one line naming the option or keyword, exit 2, nothing written. Not given, it is the EKF on raw
sensors and "none" on the ideal ones, as before."""
from __future__ import annotations

import json

import pytest

from _badinput import cli, one_error_line


@pytest.mark.parametrize("estimator", ["ekf", "cv", "hold"])
@pytest.mark.parametrize("sensors", [None, "ideal", "ideal-file"])
def test_simulate_refuses_an_estimator_with_ideal_sensors(tmp_path, estimator, sensors):
    extra = []
    if sensors == "ideal-file":  # a sensors TOML of kind ideal is the ideal suite too
        f = tmp_path / "exact.toml"
        f.write_text('kind = "ideal"\n')
        extra = ["--sensors", str(f)]
    elif sensors is not None:
        extra = ["--sensors", sensors]
    out = tmp_path / "run"
    code, _, err = cli("simulate", "--duration", "0.01", "--no-plots", *extra, "--estimator", estimator, "--out", str(out))
    line = one_error_line(err)
    assert code == 2 and "command line: key '--estimator'" in line and "raw sensors only" in line, line
    assert not out.exists()


def test_the_api_refuses_an_estimator_with_ideal_sensors():
    import wmr_codegen
    from wmr_codegen.errors import InputError

    with pytest.raises(InputError, match="wmr_codegen.simulate: key 'estimator': applies to raw sensors only"):
        wmr_codegen.simulate("example1", estimator="hold", duration=0.01)


def test_without_the_option_ideal_runs_no_estimator_and_raw_runs_the_ekf(tmp_path):
    for sensors, expected in (("ideal", "none"), ("lab", "ekf")):
        out = tmp_path / sensors
        code, _, err = cli("simulate", "--duration", "0.05", "--no-plots", "--sensors", sensors, "--out", str(out))
        assert code in (0, 3), err  # 3: it ran and (in 0.05 s) did not track; what is asked here is which estimator ran
        assert json.loads((out / "manifest.json").read_text())["inputs"]["estimator"] == expected


def test_the_option_still_chooses_the_estimator_on_raw_sensors(tmp_path):
    out = tmp_path / "hold"
    code, _, err = cli("simulate", "--duration", "0.05", "--no-plots", "--sensors", "lab", "--estimator", "hold", "--out", str(out))
    assert code in (0, 3), err  # ran (3: without tracking in 0.05 s)
    assert json.loads((out / "manifest.json").read_text())["inputs"]["estimator"] == "hold"
