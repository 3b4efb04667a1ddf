"""The filters on synthetic recordings: the numpy reference equals the emitted functions, constant
slips are found, the slip-aware filter is consistent (NEES), and it beats the generic EKF.

The truth is the model's own (1)-(3) (tests/_estimator_sim.py). Measured figures are printed
(`pytest -s`) and quoted in docs/DECISIONS.md, section "Estimator"."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import chi2

from _estimator_sim import constant_slips, paper_slips, position_rms, sensors, simulate_truth, wheel_speeds
from wmr_codegen import Model
from wmr_codegen.estimator import Estimator, load_functions
from wmr_codegen.estimator.filter import RL_PROCESS_NOISE, wrap

DT = 1e-3


@pytest.fixture(scope="module")
def model():
    return Model.load()


@pytest.fixture(scope="module")
def fns():
    return load_functions()


@pytest.fixture(scope="module")
def paper_truth(model):
    """20 s of the winding path under the slips (31) of the paper."""
    return simulate_truth(model, DT, 20000, paper_slips)


@pytest.mark.parametrize("kind, heading", [("slip", 2e-3), ("slip", None), ("cv", 2e-3), ("cv", None)])
def test_the_numpy_reference_in_double_equals_the_emitted_functions(fns, model, kind, heading):
    truth = simulate_truth(model, DT, 2000, paper_slips)
    rec = sensors(truth, np.random.default_rng(4), sigma_heading=heading)
    est = Estimator.slip_aware(fns) if kind == "slip" else Estimator.constant_velocity(fns)
    a = est.run(rec.angles, rec.gyro, rec.fixes, DT, rec.R_fix)
    b = est.run(rec.angles, rec.gyro, rec.fixes, DT, rec.R_fix, backend="numpy")
    np.testing.assert_allclose(b.xi, a.xi, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(b.P, a.P, rtol=1e-8, atol=1e-16)
    for nu_a, nu_b in zip(a.innovations, b.innovations):
        np.testing.assert_allclose(nu_b, nu_a, rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("heading, n, tol", [(2e-3, 10000, (1e-3, 2e-3, 3e-3)), (None, 30000, (2e-3, 5e-3, 2e-2))])
def test_constant_slips_are_found(fns, model, heading, n, tol):
    """Constant slips [gamma_R', gamma_L', eta'] = [0.2, -0.1, 0.15] m/s: s = 0.05 m/s, eta' = 0.15 m/s,
    b = the gyro bias (0.5 deg/s), the slip's rate a = 0; random walks set small (1e-3), as the slips
    are constant.
    With position fixes only, eta' and a heading error both make the path drift sideways and
    separate only as the path turns: 30 s instead of 10."""
    truth = simulate_truth(model, DT, n, constant_slips((0.2, -0.1, 0.15)))
    rec = sensors(truth, np.random.default_rng(1), sigma_heading=heading)
    run = Estimator.slip_aware(fns, q_s=1e-3, q_eta=1e-3, q_a=1e-3).run(rec.angles, rec.gyro, rec.fixes, DT, rec.R_fix)
    want = np.array([rec.gyro_bias, 0.05, 0.15])
    err = run.xi[-1, 3:6] - want
    sd = np.sqrt(run.P[-1].diagonal()[3:6])
    assert abs(run.xi[-1, 6]) <= 4 * math.sqrt(run.P[-1, 6, 6]) and abs(run.xi[-1, 6]) < 1e-2, run.xi[-1, 6]
    print(f"\nconstant slips, heading fix {heading}: final error b, s, eta' = {err}, filter sd {sd}")
    assert np.all(np.abs(err) <= tol), err
    assert np.all(np.abs(err) <= 4 * sd), (err, sd)
    start = run.xi[0, 3:6]
    assert np.all(np.abs(run.xi[-1, 3:6] - want) < 0.1 * np.abs(start - want) + 1e-12)


def _random_walk(rng, q, x0, n):
    return x0 + np.cumsum(np.r_[0.0, q * math.sqrt(DT) * rng.standard_normal(n - 1)])


def test_nees_is_within_the_chi_square_band_over_monte_carlo_runs(fns, model):
    """50 runs of 2 s, truth drawn from the filter's own model: initial state from N(xi0, P0),
    random-walk b, eta', the slip's rate a, s its integral plus a random walk (and the differential
    slip) at the filter's densities, white
    Gaussian encoder increments and gyro, lab fixes. ANEES at each sample against the 95 %
    band of chi^2(M n) / M."""
    est = Estimator.slip_aware(fns)
    sig_enc, N_g, q_b, q_s, q_eta, q_a = est.q_params
    M, n, every = 50, 2000, 5
    rng = np.random.default_rng(5)
    eps = np.empty((M, n + 1))
    R = np.diag([2e-4**2, 2e-4**2, 2e-3**2])
    speeds = wheel_speeds(np.arange(n) * DT)
    for m in range(M):
        x0 = rng.multivariate_normal(est.xi0, est.P0)
        b, eta, a = (_random_walk(rng, q, x, n) for q, x in ((q_b, x0[3]), (q_eta, x0[5]), (q_a, x0[6])))
        s = _random_walk(rng, q_s, x0[4], n) + np.r_[0.0, np.cumsum(a[:-1]) * DT]
        delta = _random_walk(rng, q_s, 0.0, n)
        truth = simulate_truth(model, DT, n, np.column_stack([s + delta, s - delta, eta]), speeds, tuple(x0[:3]))
        increments = speeds * DT + sig_enc * rng.standard_normal((n, 2))
        angles = np.vstack([np.zeros(2), np.cumsum(increments, axis=0)])
        gyro = truth.omega + b + N_g / math.sqrt(DT) * rng.standard_normal(n)
        fixes = np.full((n + 1, 3), np.nan)
        k = np.arange(0, n + 1, every)
        fixes[k] = truth.pose[k] + rng.standard_normal((k.size, 3)) * np.sqrt(R.diagonal())
        run = est.run(angles, gyro, fixes, DT, R)
        true_xi = np.column_stack([truth.pose, np.r_[b, b[-1]], np.r_[s, s[-1] + a[-1] * DT], np.r_[eta, eta[-1]],
                                   np.r_[a, a[-1]]])
        e = run.xi - true_xi
        e[:, 2] = wrap(e[:, 2])
        eps[m] = np.einsum("ki,kij,kj->k", e, np.linalg.inv(run.P), e)
    anees = eps.mean(axis=0)
    lo, hi = chi2.ppf([0.025, 0.975], M * 7) / M
    inside = float(np.mean((anees >= lo) & (anees <= hi)))
    print(f"\nNEES: mean ANEES {anees.mean():.3f} (7 expected), {inside:.1%} of samples in [{lo:.2f}, {hi:.2f}]")
    # Successive samples' NEES are strongly correlated (the errors are), so the share of samples
    # in the band varies from seed to seed: 90 %, 93 %, 85 %, 94 % for seeds 5-8 (time means
    # 5.64, 6.19, 6.38, 6.01). The time mean must be in the band; the share above 80 %.
    assert lo <= anees.mean() <= hi
    assert inside >= 0.80


def test_the_slip_aware_filter_beats_the_generic_one_on_a_slipping_lab_trajectory(fns, paper_truth):
    """The slips (31), lab sensors: fixes at 200 Hz with 0.2 mm (and 2 mrad), 4096-count encoders,
    gyro 0.014 deg/s/sqrt(Hz) with a 0.5 deg/s bias. Position RMS after the first 5 s. The generic
    filter runs with robot_localization's default process noise and at its best over a grid
    of process noise and encoder-speed noise scalings, so that no tuning of it wins."""
    truth = paper_truth
    results = {}
    for heading in (2e-3, None):
        rec = sensors(truth, np.random.default_rng(1), sigma_heading=heading)
        slip = Estimator.slip_aware(fns).run(rec.angles, rec.gyro, rec.fixes, DT, rec.R_fix)
        rms_slip = position_rms(slip.xi, truth, 5000)
        generic = {}
        base = Estimator.constant_velocity(fns)
        for pose_scale, vel_scale, speed_scale in [(1, 1, 1), (0.1, 100, 100), (0.1, 100, 1e4), (10, 1e4, 1e4)]:
            q = np.array(RL_PROCESS_NOISE) * np.array([pose_scale] * 3 + [vel_scale] * 2)
            est = dataclasses.replace(base, q_params=q, sensor_noise=base.sensor_noise * [speed_scale, 1])
            run = est.run(rec.angles, rec.gyro, rec.fixes, DT, rec.R_fix)
            generic[(pose_scale, vel_scale, speed_scale)] = position_rms(run.xi, truth, 5000)
        raw = math.sqrt(2) * 2e-4
        results[heading] = (rms_slip, generic[(1, 1, 1)], min(generic.values()))
        print(
            f"\nheading fix {heading}: position RMS slip-aware {rms_slip * 1e3:.3f} mm, generic (robot_localization "
            f"defaults) {generic[(1, 1, 1)] * 1e3:.3f} mm, generic best {min(generic.values()) * 1e3:.3f} mm "
            f"(raw fixes {raw * 1e3:.3f} mm); generic grid {[(k, round(v * 1e3, 3)) for k, v in generic.items()]}"
        )
        assert rms_slip < raw
        assert rms_slip < 0.5 * min(generic.values())
