"""A sweep's rows carry the verdict `simulate` gives a run (sim.verdict): never `ok` for a run that does
not track, judged against the spec's tracking bound (else its [success] max_abs_e), while `success`
stays the spec's own bounds."""
from __future__ import annotations

from pathlib import Path

import pytest

LAB = (Path(__file__).resolve().parents[1] / "wmr_codegen/data/sensors/lab.toml").read_text()


def test_a_sweep_row_on_the_20_ms_lab_suite_is_judged_on_its_estimate_and_success_stays_the_spec_s(tmp_path):
    """The 20 ms latency once sent the EKF kilometres off while the rows said ok. With the
    delayed-horizon estimator it stays within a few millimetres; the rows' status is judged on the
    estimate all the same: estimator_diverged exactly where it is above the bound the sensors
    justify, and never ok there."""
    import wmr_codegen

    suite = tmp_path / "lab20ms.toml"
    suite.write_text(LAB.replace("latency = 0.007 ", "latency = 0.02  "))
    spec = tmp_path / "spec.toml"
    spec.write_text(f'scenario = "example1"\nruns = 2\nduration = 2.0\nsensors = "{suite}"\n'
                    '[[controller]]\nname = "proposed"\n[vary]\ntau_max = 30.0\n'
                    '[success]\nmax_abs_e = 1e6\nmax_abs_tau = 1e6\n')
    df = wmr_codegen.sweep(str(spec), None, progress=False, threads=1)
    above = df["estimator_rms_position_error"] > df["estimator_bound"]
    assert ((df["status"] == "estimator_diverged") == above).all(), df[["status", "message"]]
    assert not ((df["status"] == "ok") & above).any()
    assert (df["estimator_rms_position_error"] < 3e-3).all()  # the fixes in flight are fused at their own time
    # success is the spec's own (here: finished, any error): a row can succeed and not track
    assert df["success"].all() and df["finished"].all()


def test_a_sweep_judges_its_rows_against_its_tracking_bound_else_its_success_bound(tmp_path):
    import wmr_codegen
    from wmr_codegen.errors import InputError
    from wmr_codegen.sim.sweep.spec import load_spec

    body = ('scenario = "example1"\nruns = 2\nduration = 4.0\n{top}[[controller]]\nname = "proposed"\n[vary]\n'
            'tau_max = 30.0\nslip_scale = [0.0, 1.0]\n[success]\nmax_abs_e = {e}\nmax_abs_tau = 30.0\n')
    spec = tmp_path / "spec.toml"
    spec.write_text(body.format(top="", e="5.0"))  # 4 s leave 0.4 m of error: within 5 m
    plain = load_spec(spec)
    assert plain.status_bound() == (1.0, 1.0) and "tracking_bound" not in plain.to_json()  # ok: within 1 m at most
    assert (wmr_codegen.sweep(str(spec), None, progress=False, threads=1)["status"] == "ok").all()
    spec.write_text(body.format(top="tracking_bound = [0.025, 0.013]\n", e="5.0"))
    df = wmr_codegen.sweep(str(spec), None, progress=False, threads=1)
    assert not (df["status"] == "ok").any() and df["success"].all()  # success stays the spec's own
    assert (df["tracking_bound_1"] == 0.025).all() and (df["tracking_bound_2"] == 0.013).all()
    spec.write_text(body.format(top="tracking_bound = -1.0\n", e="5.0"))
    with pytest.raises(InputError) as exc:
        load_spec(spec)
    assert exc.value.key == "tracking_bound"
