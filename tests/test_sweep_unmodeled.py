"""Sweeps over the unmodeled dynamics (issue 15, items 3-4): `vary.unmodeled`, several scenarios,
the `feasible` column, success among feasible runs, and a row rerun alone."""
from __future__ import annotations

import shlex

import numpy as np
import pytest

import wmr_codegen
from wmr_codegen.cli import main
from wmr_codegen.errors import InputError
from wmr_codegen.sim.sweep.report import rerun_command, write_params_file
from wmr_codegen.sim.sweep.run import resolve_spec
from wmr_codegen.sim.sweep.spec import load_spec

SPEC = """
scenario = ["example1", "example2"]
duration = 2.0
runs = 8
seed = 5
chunk = 2

[[controller]]
name = "proposed"

[vary]
slip_scale = [0.0, 3.0]
tau_max = 30.0
[vary.params]
m_c = [0.8, 1.2]
[vary.unmodeled]
friction_coulomb_R = [0.0, 1.0]
friction_viscous_L = [0.0, 0.05]
payload_mass = [0.0, 20.0]
payload_dy = [-0.1, 0.1]
motor_lag = [0.0, 0.01]

[success]
max_abs_e = [0.5, 0.5]
max_abs_tau = 30.0
"""


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    d = tmp_path_factory.mktemp("unmodeled")
    (d / "spec.toml").write_text(SPEC)
    out = d / "out"
    return d / "spec.toml", out, wmr_codegen.sweep(d / "spec.toml", out, threads=2, progress=False)


def test_every_point_runs_in_every_scenario_with_its_feasibility(swept):
    spec_file, out, df = swept
    spec = resolve_spec(spec_file)
    assert spec.points == 4 and len(df) == 8
    assert sorted(df["run_id"]) == list(range(8))
    assert set(df["scenario"]) == {"example1", "example2"}
    for col in ("friction_coulomb_R", "payload_mass", "motor_lag"):
        assert df.groupby("point")[col].nunique().max() == 1  # the same robot in both scenarios
    assert df["feasible"].dtype == bool
    slips = df.sort_values("slip_scale")
    assert slips["feasible"].iloc[0] and not slips["feasible"].iloc[-1]  # the least slip is feasible, the most (near 3x) is not
    text = (out / "report.md").read_text()
    assert "## Success among the feasible runs" in text and "| proposed | example2 |" in text
    assert (out / "feasible_success_vs_factors.png").is_file() or not df["feasible"].any()


def test_a_row_reruns_alone_through_simulate_with_its_unmodeled_plant(swept, tmp_path):
    """The row's parameter table carries its friction, payload and lag: simulate gives the same figures."""
    spec_file, out, df = swept
    spec = resolve_spec(spec_file)
    row = df[df["scenario"] == "example2"].iloc[0]
    from wmr_codegen.model import Model

    pfile = tmp_path / "row.toml"
    assert write_params_file(row, Model.load().params, pfile)
    cmd = shlex.split(rerun_command(row, spec, str(pfile)))
    assert cmd[cmd.index("--scenario") + 1] == "example2"
    dest = tmp_path / "rerun"
    cmd[cmd.index("--out") + 1] = str(dest)
    from wmr_codegen.cli.common import exit_status

    assert main(cmd[1:] + ["--no-plots"]) == exit_status(row["status"])  # the row's verdict, and its exit status
    import json

    summary = json.loads((dest / "summary.json").read_text())
    np.testing.assert_allclose(summary["steady_state_max_abs_e"], [row["steady_state_max_abs_e_1"], row["steady_state_max_abs_e_2"]],
                               rtol=1e-9)
    assert summary["status"] == row["status"] and summary["message"] == row["message"]


@pytest.mark.parametrize("edit,key,reason", [
    ("motor_lag = [0.0, 0.01]\nmotor_top_speed = [15.0, 20.0]", "vary.unmodeled.motor_top_speed", "one value"),
    ("motor_lag = [0.0, 0.01]\nwheel_count = 2.0", "vary.unmodeled.wheel_count", "unknown key"),
    ("motor_lag = [0.0, 0.01]\nfriction_coulomb_L = [-1.0, 1.0]", "vary.unmodeled.friction_coulomb_L", "must not be negative"),
    ("motor_lag = [0.0, 20.0]", "vary.unmodeled.motor_lag", "at most 10"),
])
def test_a_bad_vary_unmodeled_is_refused_naming_the_key(edit, key, reason, tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(SPEC.replace("motor_lag = [0.0, 0.01]", edit))
    with pytest.raises(InputError) as exc:
        load_spec(p)
    assert exc.value.key == key and reason in exc.value.reason, str(exc.value)


def test_the_packaged_unmodeled_spec():
    spec = resolve_spec("unmodeled")
    assert spec.scenarios == ("example1", "example2") and spec.sensors == "lab"
    assert [c.law for c in spec.controllers] == [None, "linear", "world"]
    assert spec.points * 6 == spec.runs == 384
    assert spec.success == {"max_abs_e": 0.025, "max_abs_e_2": 0.013, "max_abs_tau": 5.0, "max_saturated_fraction": 0.0,
                            "max_tau_variation": 0.05}
    f = spec.factors
    assert (f["slip_scale"].a, f["slip_scale"].b) == (0.0, 1.5) and (f["motor_lag"].a, f["motor_lag"].b) == (0.0, 0.01)
    assert f["payload_mass"].b == 20.0 and f["friction_coulomb_R"].b == 1.0 and f["friction_viscous_L"].b == 0.05
    assert all((f[f"{k}_factor"].a, f[f"{k}_factor"].b) == (0.7, 1.3) for k in ("m_c", "I_c", "m_w", "I_w"))
