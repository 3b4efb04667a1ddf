"""The covariance in float32: the Joseph form, mirrored, stays symmetric positive definite over
1e5 samples; the plain form (I - KH) P does not, where the fix is far better than the prior.

float32 is emulated by the numpy reference (Estimator.run(backend="numpy", dtype=np.float32)):
every matrix product, sum, solve and the correction are carried out in float32; the motion
model's numbers (f, F, G, Q) come from the emitted functions in double, rounded to float32."""
from __future__ import annotations

import numpy as np
import pytest

from _estimator_sim import paper_slips, position_rms, sensors, simulate_truth
from wmr_codegen import Model
from wmr_codegen.estimator import Estimator, load_functions

DT = 1e-3


@pytest.fixture(scope="module")
def fns():
    return load_functions()


@pytest.fixture(scope="module")
def model():
    return Model.load()


def _spectrum(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sample: the largest |P - P^T| relative to max |P|, and the smallest eigenvalue of the
    symmetric part, both computed in double from the float32 matrices."""
    P = P.astype(np.float64)
    asym = np.abs(P - np.swapaxes(P, 1, 2)).max(axis=(1, 2)) / np.abs(P).max(axis=(1, 2))
    return asym, np.linalg.eigvalsh((P + np.swapaxes(P, 1, 2)) / 2)[:, 0]


# Slow (1e5 float32 samples of each form): test_estimator_c's float build keeps P symmetric positive
# definite on the exported C in the default run.
@pytest.mark.slow
def test_joseph_covariance_stays_symmetric_positive_definite_over_1e5_float32_samples(fns, model):
    """100 s at 1 kHz, the slips (31), lab sensors with heading fixes."""
    truth = simulate_truth(model, DT, 100_000, paper_slips)
    rec = sensors(truth, np.random.default_rng(3))
    run = Estimator.slip_aware(fns).run(rec.angles, rec.gyro, rec.fixes, DT, rec.R_fix, backend="numpy", dtype=np.float32)
    assert run.P.dtype == np.float32 and np.isfinite(run.P).all()
    assert all(np.array_equal(P, P.T) for P in run.P)  # mirrored: bitwise symmetric
    _, lam_min = _spectrum(run.P)
    rms = position_rms(run.xi.astype(float), truth, 5000)
    print(f"\nfloat32, 1e5 samples: smallest eigenvalue of P {lam_min.min():.3g}, position RMS {rms * 1e3:.3f} mm")
    assert lam_min.min() > 0
    assert rms < 3e-4  # and the float32 filter still filters


def test_the_plain_form_loses_definiteness_on_the_first_fix_from_an_unknown_pose(fns, model):
    """Start 1 m and 1 rad uncertain (P0 position 1 m^2, heading 1 rad^2), first fix 0.2 mm:
    K = P/(P + R) rounds to 1 in float32, so (1 - K) P is exactly 0 for the position, and the
    plain form leaves a singular P; the Joseph form gives (1-K)^2 P + K^2 R = R."""
    truth = simulate_truth(model, DT, 200, paper_slips)
    rec = sensors(truth, np.random.default_rng(1))
    results = {}
    for kind in ("slip", "cv"):
        base = Estimator.slip_aware(fns) if kind == "slip" else Estimator.constant_velocity(fns)
        P0 = base.P0.copy()
        P0[0, 0] = P0[1, 1] = P0[2, 2] = 1.0
        est = base.with_initial(P0=P0)
        for form in ("joseph", "plain", "plain_mirrored"):
            run = est.run(rec.angles, rec.gyro, rec.fixes, DT, rec.R_fix, backend="numpy", dtype=np.float32, form=form)
            results[kind, form] = _spectrum(run.P)[1]
        print(f"\n{kind}: smallest eigenvalue after the first fix: Joseph {results[kind, 'joseph'][0]:.3g}, "
              f"plain {results[kind, 'plain'][0]:.3g}, plain mirrored {results[kind, 'plain_mirrored'][0]:.3g}")
        assert results[kind, "joseph"].min() > 0
        assert results[kind, "plain"][0] <= 0 and results[kind, "plain_mirrored"][0] <= 0


@pytest.mark.slow  # the mechanism behind the Joseph form's choice, shown once; the choice itself is tested above
def test_the_plain_form_is_indefinite_most_of_the_time_with_micrometre_fixes_at_1khz(fns, model):
    """The generic filter, fixes of 1 um and 10 urad at every sample for 10 s (what a very good
    motion-capture system at rest approaches): the plain form is indefinite in most samples,
    the Joseph form in none. The slip-aware filter lost definiteness once in the plain form
    in the same run (not asserted)."""
    truth = simulate_truth(model, DT, 10_000, paper_slips)
    rec = sensors(truth, np.random.default_rng(1), sigma_pos=1e-6, sigma_heading=1e-5, fix_every=1)
    est = Estimator.constant_velocity(fns)
    lam = {}
    for form in ("joseph", "plain_mirrored"):
        run = est.run(rec.angles, rec.gyro, rec.fixes, DT, rec.R_fix, backend="numpy", dtype=np.float32, form=form)
        lam[form] = _spectrum(run.P)[1]
    share = float(np.mean(lam["plain_mirrored"] <= 0))
    print(f"\nplain form indefinite in {share:.1%} of samples; Joseph smallest eigenvalue {lam['joseph'].min():.3g}")
    assert lam["joseph"].min() > 0
    assert share > 0.5


def test_the_plain_form_is_not_symmetric_the_joseph_form_is(fns, model):
    truth = simulate_truth(model, DT, 5000, paper_slips)
    rec = sensors(truth, np.random.default_rng(2))
    est = Estimator.slip_aware(fns)
    asym = {}
    for form in ("joseph", "plain"):
        run = est.run(rec.angles, rec.gyro, rec.fixes, DT, rec.R_fix, backend="numpy", dtype=np.float32, form=form)
        asym[form] = _spectrum(run.P)[0].max()
    print(f"\nlargest |P - P^T| / max|P|: Joseph {asym['joseph']:.3g}, plain {asym['plain']:.3g}")
    assert asym["joseph"] == 0 and asym["plain"] > 1e-9  # measured 4.7e-9 (7 states; 1.3e-7 with 6)


def test_the_emitted_functions_compiled_as_float32_c_keep_p_symmetric_positive_definite(fns, model, tmp_path):
    """Not the numpy emulation: the emitted ekf_predict and ekf_update_pose themselves, as CasADi's
    C in single precision (tests/_estimator_c.py), over 1e5 samples of the lab run."""
    from _estimator_c import compile_float

    from wmr_codegen.cbuild import find_compiler

    cc = find_compiler()
    if cc is None:
        pytest.skip("no C compiler")
    k = compile_float([fns["ekf_predict"], fns["ekf_update_pose"]], tmp_path, cc)
    truth = simulate_truth(model, DT, 100_000, paper_slips)
    rec = sensors(truth, np.random.default_rng(3))
    est = Estimator.slip_aware(fns)
    xi, P = est.xi0.astype(np.float32), est.P0.astype(np.float32)
    u = np.column_stack([np.diff(rec.angles, axis=0), rec.gyro])
    lam_min, xs = np.inf, np.empty((truth.n + 1, est.xi0.size))
    R = rec.R_fix.astype(np.float32)
    for i in range(truth.n + 1):
        if i:
            xi, P = k["ekf_predict"](xi, P, u[i - 1], est.q_params, DT)
        if not np.isnan(rec.fixes[i, 0]):
            xi, P = k["ekf_update_pose"](xi, P, rec.fixes[i], R)[:2]
            lam_min = min(lam_min, float(np.linalg.eigvalsh(P.astype(np.float64))[0]))
            assert np.array_equal(P, P.T)
        xs[i] = xi
    rms = position_rms(xs, truth, 5000)
    print(f"\nfloat32 C of the emitted functions, 1e5 samples: smallest eigenvalue after an update {lam_min:.3g}, "
          f"position RMS {rms * 1e3:.3f} mm")
    assert lam_min > 0 and np.isfinite(xs).all()
    assert rms < 3e-4
