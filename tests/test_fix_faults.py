"""Faults of the fixes: the suites' outages and outliers, the firmware's innovation gate and its reset.

The stage (sensors.stage.raw_frame) loses every fix in an outage and displaces an outlier by
exactly outlier_size along its own noise's direction; the firmware (estimator.firmware) rejects
a fix outside the chi-square gate, leaving the estimate as if the fix had been lost, resets
its pose after reset_after rejections in a row, and fuses the first fixes ungated until it
has converged; the exported double C does the same bit for bit.
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from _estimator_frames import drive
from wmr_codegen.errors import InputError
from wmr_codegen.estimator.firmware import DECISION, build_firmware
from wmr_codegen.estimator.functions import Buffered, load_functions
from wmr_codegen.sensors import stage
from wmr_codegen.sensors.suite import FAULT_KEYS, load_suite

LAB = (load_suite("lab").to_toml().split("[faults]")[0])
RATE = 1000.0


def suite_file(tmp_path, faults: dict | None, name="s.toml"):
    text = LAB + ("" if faults is None else "[faults]\n" + "".join(f"{k} = {v!r}\n" for k, v in faults.items()))
    p = tmp_path / name
    p.write_text(text)
    return p


FAULTS = {"outage_start": 0.2, "outage_length": 0.1, "outage_period": 0.0, "outlier_probability": 0.2, "outlier_size": 0.5}


def test_a_suite_without_faults_has_none_and_one_with_them_states_all_five(tmp_path):
    clean = load_suite(suite_file(tmp_path, None))
    assert not clean.has_faults and all(getattr(clean, k) == 0 for k in FAULT_KEYS)
    faulty = load_suite(suite_file(tmp_path, FAULTS, "f.toml"))
    assert faulty.has_faults and all(getattr(faulty, k) == v for k, v in FAULTS.items())
    again = tmp_path / "again.toml"
    again.write_text(faulty.to_toml())
    assert load_suite(again) == load_suite(again) and all(getattr(load_suite(again), k) == v for k, v in FAULTS.items())


@pytest.mark.parametrize("faults, key, reason", [
    ({k: v for k, v in FAULTS.items() if k != "outlier_size"}, "faults.outlier_size", "missing"),
    ({**FAULTS, "outage_period": 0.05}, "faults.outage_period", "must exceed outage_length"),
    ({**FAULTS, "outlier_probability": 1.0}, "faults.outlier_probability", "below 1"),
    ({**FAULTS, "outage_length": -1.0}, "faults.outage_length", "negative"),
    ({**FAULTS, "burst": 1.0}, "faults.burst", "unknown key"),
])
def test_a_bad_faults_table_names_the_key(tmp_path, faults, key, reason):
    with pytest.raises(InputError) as err:
        load_suite(suite_file(tmp_path, faults))
    assert err.value.key == key and reason in err.value.reason


def frames_of(suite, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The stage's raw frames at rest at a pose (the delay line full of it), and the draws."""
    L = suite.latency_samples(RATE)
    x, sens = ca.SX.sym("x", 5), ca.SX.sym("s", stage.n_sensor_state(suite, RATE))
    d, k, p, w = ca.SX.sym("d", stage.RAW_DRAWS), ca.SX.sym("k"), ca.SX.sym("p", len(stage.SENSOR_THETA)), ca.SX.sym("w")
    frame, _ = stage.raw_frame(suite, RATE, x, sens, d, k, p, w)
    f = ca.Function("f", [x, sens, d, k, p, w], [frame])
    pose = np.array([1.0, 2.0, 0.3])
    s0 = np.r_[0.0, 0.0, 0.0, np.tile(pose, L)]
    th = stage.theta_values(suite, RATE, (0, 0, 0))[: len(stage.SENSOR_THETA)]
    draws = np.random.default_rng(seed).standard_normal((n, stage.RAW_DRAWS))
    out = np.array(f.map(n)(np.r_[pose, 0, 0], s0, draws.T, np.arange(n), th, 0.0)).T
    return out, draws


def test_outages_lose_every_fix_and_outliers_are_displaced_by_their_size(tmp_path):
    clean, faulty = load_suite(suite_file(tmp_path, None)), load_suite(suite_file(tmp_path, FAULTS, "f.toml"))
    n = 1000
    a, draws = frames_of(clean, n)
    b, _ = frames_of(faulty, n)
    since = np.arange(n) * (1 / RATE) - 0.2  # the arrival time into the outage, as the stage computes it
    out = (since >= 0) & (since < 0.1)
    assert a[out, 6].sum() == np.sum(out & (np.arange(n) % 5 == 0)) >= 20 and b[out, 6].sum() == 0  # a fix every 5 ms, none lost
    assert np.array_equal(a[~out, 6], b[~out, 6])
    valid = b[:, 6] == 1
    outlier = valid & (draws[:, 5] > math.sqrt(2) * __import__("scipy.special", fromlist=["erfinv"]).erfinv(1 - 2 * 0.2))
    assert 0.12 < outlier.sum() / valid.sum() < 0.28
    shift = b[:, 3:5] - a[:, 3:5]
    assert np.array_equal(shift[valid & ~outlier], np.zeros(((valid & ~outlier).sum(), 2)))
    assert np.allclose(np.hypot(*shift[outlier].T), 0.5, rtol=0, atol=1e-12)
    direction = np.arctan2(shift[outlier, 1], shift[outlier, 0])
    noise = np.arctan2(draws[outlier, 3], draws[outlier, 2])
    assert np.allclose(np.cos(direction - noise), 1.0)
    assert np.array_equal(a[:, 5], b[:, 5]) and np.array_equal(a[:, :3], b[:, :3])  # headings, encoders and gyro untouched


def test_periodic_outages_repeat():
    from wmr_codegen.sensors.suite import SensorSuite

    s = SensorSuite("p", "raw", 4096, 2.4e-4, 0.0, 0.0, 200.0, 2e-4, 2e-3, 0.007, 0.0, outage_start=0.1, outage_length=0.05,
                    outage_period=0.2)
    f, _ = frames_of(s, 1000)
    since = np.arange(1000) * (1 / RATE) - 0.1
    lost = (since >= 0) & (np.fmod(since, 0.2) < 0.05)
    assert f[lost, 6].sum() == 0 and f[~lost & (np.arange(1000) % 5 == 0), 6].all()


@pytest.fixture(scope="module")
def firmware():
    fns = load_functions().functions
    return build_firmware(fns, "ekf", 7, True)


def params(**settings) -> np.ndarray:
    return stage.firmware_param_values(load_suite("lab"), RATE, settings)


def run(fw, frames, p, pose0):
    step = Buffered(fw.step_report)
    s = fw.initial_state(pose0)
    meas, report = [], []
    for fr in frames:
        m, s, r = step(s, fr, p, 1 / RATE)
        meas.append(m)
        report.append(r)
    return np.array(meas), np.array(report)


def test_an_outlier_is_rejected_and_leaves_the_estimate_as_a_lost_fix_would(firmware):
    frames, truth = drive(3000, 11, dropout=0.0)
    k = 2000
    assert frames[k, 6] == 1
    bad, lost = frames.copy(), frames.copy()
    bad[k, 3] += 1.0
    lost[k, 6] = 0
    m_bad, r_bad = run(firmware, bad, params(), truth[0])
    m_lost, _ = run(firmware, lost, params(), truth[0])
    assert r_bad[k, 4] == DECISION["rejected"] and r_bad[k, 3] > 1e6
    assert np.array_equal(m_bad.view(np.uint64), m_lost.view(np.uint64))
    # Without the gate it is fused, and the estimate jumps
    m_open, r_open = run(firmware, bad, params(innovation_gate=0.0), truth[0])
    assert r_open[k, 4] == DECISION["fused"]
    assert np.abs(m_open[k:, 0] - truth[k:, 0]).max() > 0.1


def test_after_reset_after_rejections_the_pose_is_reset_to_the_fix(firmware):
    frames, truth = drive(4000, 12, dropout=0.0)
    k0 = 2000
    moved = frames.copy()
    moved[k0:, 3] += 0.5  # from k0 on the fixes say the robot is 0.5 m further in x: the estimate has drifted
    m, r = run(firmware, moved, params(), truth[0])
    fixes = np.flatnonzero(moved[:, 6] == 1)
    after = fixes[fixes >= k0]
    decisions = r[after, 4]
    assert list(decisions[:11]) == [DECISION["rejected"]] * 10 + [DECISION["reset"]]
    assert (decisions[11:] == DECISION["fused"]).all()
    reset = after[10]
    # the EKF's pose is the fix's; the present estimate follows the shifted path within a few mm
    assert np.abs(m[reset + 50 :, 0] - (truth[reset + 50 :, 0] + 0.5)).max() < 5e-3
    # reset_after = 0: never a reset; the shifted fixes are rejected until dead reckoning has grown P to cover them
    _, r0 = run(firmware, moved, params(reset_after=0.0), truth[0])
    assert (r0[after[:50], 4] == DECISION["rejected"]).all() and not (r0[:, 4] == DECISION["reset"]).any()


def test_the_first_fixes_are_fused_ungated_while_the_filter_converges(firmware):
    frames, truth = drive(300, 13, dropout=0.0)
    pose0 = truth[0] + np.array([0.1, 0.0, 0.0])  # 10 cm off: the first fixes are far outside the gate
    _, r = run(firmware, frames, params(), pose0)
    seen = r[r[:, 4] >= 0]
    assert seen[0, 3] > 30 and (seen[:10, 4] == DECISION["fused"]).all()
    assert (seen[10:, 4] == DECISION["fused"]).all() and seen[10:, 3].max() < 30


def test_the_double_c_gates_and_resets_as_the_casadi_step_bit_for_bit(firmware):
    from pathlib import Path

    from wmr_codegen.estimator.cbuild import load_estimator
    from wmr_codegen.model import packaged_generated_dir

    c_dir = Path(packaged_generated_dir()) / "c"
    frames, truth = drive(2600, 14, dropout=0.0)
    frames[1500:, 3] += 0.5
    frames[1200, 4] -= 1.0  # and one outlier
    p = params()
    m_ref, r_ref = run(firmware, frames, p, truth[0])
    est = load_estimator(c_dir, "double", firmware.n_state)
    assert est.init(truth[0], p) == 0
    m, r = np.empty_like(m_ref), np.empty_like(r_ref)
    for k, fr in enumerate(frames):
        status, m[k] = est.step(fr, 1 / RATE)
        assert status == 0
        nu, nis, decision, _ = est.fix_report()
        r[k] = [*nu, nis, decision] if decision >= 0 else [0, 0, 0, 0, decision]
    assert np.array_equal(m.view(np.uint64), m_ref.view(np.uint64))
    assert np.array_equal(r[:, 4], r_ref[:, 4]) and {0, 1, 2} <= set(r[:, 4].astype(int))
    assert np.array_equal(r[:, :4].view(np.uint64), r_ref[:, :4].view(np.uint64))


def faulted_lab(tmp_path, start: float, name: str):
    return suite_file(tmp_path, {"outage_start": start, "outage_length": 1.0, "outage_period": 0.0, "outlier_probability": 0.05,
                                 "outlier_size": 1.0}, name)


def test_in_the_loop_every_outlier_is_rejected_and_the_estimate_recovers_after_a_1_s_outage(tmp_path):
    import wmr_codegen
    from wmr_codegen.replay.log import from_frames
    from wmr_codegen.replay.run import replay

    run = wmr_codegen.simulate("example1", sensors=faulted_lab(tmp_path, 1.0, "f.toml"), duration=3.0, tau_max=30, seed=2)
    res = run.result
    assert res.status == "finished"
    valid = np.flatnonzero(res.frames[6] == 1)
    assert not np.any((valid >= 1000) & (valid < 2000))  # the outage
    off = np.hypot(*(res.frames[3:5, valid] - res.x[:2, np.maximum(valid - 7, 0)]))
    outliers = valid[off > 0.5]
    assert 0.02 < outliers.size / valid.size < 0.09
    log = from_frames(res.t, res.frames, 7, True, res.x[:3], res.tau)
    rp = replay(log, load_suite("lab"), engine="casadi")
    assert np.array_equal(rp.result.meas.view(np.uint64), res.meas.view(np.uint64))
    decision = rp.result.report[4]
    assert (decision[outliers] == DECISION["rejected"]).all()
    assert np.sum(decision == DECISION["rejected"]) == outliers.size and rp.summary["resets"] == 0
    err = np.hypot(*(res.meas[:2] - res.x[:2]))
    t = res.t
    assert err[(t > 0.5) & (t < 1.0)].max() < 2e-3  # outliers alone change nothing
    assert err[(t > 1.0) & (t < 2.0)].max() > 5e-3  # dead reckoning through the outage drifts
    assert err[t > 2.1].max() < 2e-3  # and the first fixes after it bring it back


@pytest.mark.slow
# Not met since the slip's rate entered the EKF: an outage inside the steady-state window drifts by
# (31)'s s'' T^3 / 6 (docs/DECISIONS.md, section 22, "the fault case again"); strict, so that meeting it shows.
@pytest.mark.xfail(strict=True, reason="a 1 s outage inside the steady state drifts 90-100 mm (DECISIONS 22)")
@pytest.mark.parametrize("scenario", ["example1", "example2"])
def test_lab_row_with_a_1_s_outage_and_5_percent_outliers_of_1_m(tmp_path, scenario):
    """The issue's case (40 s, the smooth default, the compiled loop, seed 0): an outage before the
    steady state keeps the lab row and the estimator's RMS within 2x the clean run's; one inside it
    does not diverge and recovers, but the 1 s of dead reckoning drifts about 0.2 m, the RMS over
    the window is tens of times the clean run's and the recovery needs more than 5 N m
    (docs/DECISIONS.md, "Faults of the fixes", where the figures are)."""
    import wmr_codegen

    clean = wmr_codegen.simulate(scenario, sensors="lab", tau_max=30, seed=0).summary
    early = wmr_codegen.simulate(scenario, sensors=faulted_lab(tmp_path, 4.0, "early.toml"), tau_max=30, seed=0).summary
    assert early["status"] == "ok"
    assert early["estimator_rms_position_error"] <= 2 * clean["estimator_rms_position_error"]
    assert max(early["steady_state_peak_abs_tau"]) <= 5.0 and max(early["tau_variation"]) <= 0.05
    assert early["steady_state_saturated_fraction"] == 0.0 and early["clipped_fraction"] == 0.0
    late = wmr_codegen.simulate(scenario, sensors=faulted_lab(tmp_path, 25.0, "late.toml"), tau_max=30, seed=0)
    s = late.summary
    assert s["status"] == "ok" and max(s["tau_variation"]) <= 0.05 and s["steady_state_saturated_fraction"] == 0.0
    res = late.result
    err = np.hypot(*(res.meas[:2] - res.x[:2]))
    assert err[res.t > 27.5].max() < 2e-3  # recovered
    assert 0.05 < err[(res.t > 25) & (res.t < 26)].max() < 0.5  # the drift of 1 s of dead reckoning
