"""The exported C estimator equals the CasADi firmware: compiled here, loaded back, compared.

The double build equals `estimator.firmware`'s step bit for bit (meas and the whole state,
every sample) on long realistic and wild frame sequences, for the packaged generated/c (slip-
aware EKF, lab suite at 1 kHz) and for exports of other configurations; the float32 build
stays within the bound stated here and keeps P bitwise symmetric and positive definite; the
API is fuzzed like the controller's (tests/test_c_fuzz.py): non-finite frames, bad flags, bad
dt and NULL pointers are refused with the state unchanged, finite frames never give NaN.
"""
from __future__ import annotations

import ctypes
import shutil

import numpy as np
import pytest

from _estimator_frames import drive, random_frames
from wmr_codegen import Model
from wmr_codegen.estimator import load_functions
from wmr_codegen.estimator.cbuild import load_estimator
from wmr_codegen.estimator.cexport import DEFAULT_SUITE, default_firmware, export_c
from wmr_codegen.sensors.suite import load_suite
from wmr_codegen.estimator.firmware import build_firmware
from wmr_codegen.sensors.stage import firmware_param_values
from wmr_codegen.sensors.suite import load_suite

WMR_OK, WMR_ERR_INPUT, WMR_ERR_OUTPUT = 0, 1, 2
DT = 1e-3
# float32 against double on the lab run (the frames of _estimator_frames.drive, seed 1),
# measured: 3.8e-5 m of position, 2.0e-6 rad of heading and 0.030 rad/s of wheel speed over
# 1e5 samples (100 s; the path reaches 60 m from the start, where an ULP of float32 is 4e-6 m);
# 3.6e-6 m of position over the first 1e4 (10 s).
FLOAT_POS_BOUND_100S, FLOAT_POS_BOUND_10S = 1e-4, 1e-5
FLOAT_HEADING_BOUND, FLOAT_SPEED_BOUND = 1e-5, 0.1


@pytest.fixture(scope="module")
def fns():
    return load_functions().functions


@pytest.fixture(scope="module")
def params():
    return firmware_param_values(load_suite("lab"), 1000.0)


@pytest.fixture(scope="module")
def packaged(fns, repo):
    fw = default_firmware(fns, load_suite(DEFAULT_SUITE))
    return fw, {p: load_estimator(repo / "generated" / "c", p, fw.n_state) for p in ("double", "float")}


def _exported(fw, repo, tmp):
    c_dir = export_c(fw, Model.load().params, tmp)
    shutil.copy(repo / "generated" / "c" / "wmr_controller.h", c_dir)
    return {p: load_estimator(c_dir, p, fw.n_state) for p in ("double", "float")}


def casadi_run(fw, state0, frames, params):
    """The CasADi step sample by sample: (meas (n, 5), states (n, N))."""
    s, meas, states = state0, [], []
    for f in frames:
        m, s = fw.step(s, f, params, DT)
        meas.append(np.array(m).ravel())
        states.append(np.array(s).ravel())
    return np.array(meas), np.array(states)


def c_run(est, pose0, frames, params):
    assert est.init(pose0, params) == WMR_OK
    meas, states = np.empty((len(frames), 5)), np.empty((len(frames), est.n_state))
    for k, f in enumerate(frames):
        status, meas[k] = est.step(f, DT)
        assert status == WMR_OK, k
        states[k] = est.state()
    return meas, states


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def test_init_gives_the_firmware_initial_state(packaged, params):
    fw, libs = packaged
    pose = [0.3, -1.2, 2.5]
    assert libs["double"].init(pose, params) == WMR_OK
    assert np.array_equal(bits(libs["double"].state()), bits(fw.initial_state(pose)))


def test_double_build_equals_casadi_bit_for_bit_on_20000_realistic_frames(packaged, params):
    """20 s of the lab suite: fixes every 5 samples, 7 samples late, 2 % lost."""
    fw, libs = packaged
    frames, truth = drive(20_000, seed=3)
    ref = casadi_run(fw, fw.initial_state(truth[0]), frames, params)
    got = c_run(libs["double"], truth[0], frames, params)
    assert np.array_equal(bits(got[0]), bits(ref[0])) and np.array_equal(bits(got[1]), bits(ref[1]))
    assert np.sqrt(np.mean(np.sum((ref[0][5000:, :2] - truth[5000:, :2]) ** 2, axis=1))) < 1e-3  # and it estimates


def test_double_build_equals_casadi_bit_for_bit_on_5000_wild_frames(packaged, params):
    fw, libs = packaged
    frames = random_frames(5000, seed=4)
    ref = casadi_run(fw, fw.initial_state([0, 0, 0]), frames, params)
    got = c_run(libs["double"], [0, 0, 0], frames, params)
    assert np.array_equal(bits(got[0]), bits(ref[0])) and np.array_equal(bits(got[1]), bits(ref[1]))


@pytest.mark.parametrize("kind, latency, heading", [("cv", 7, True), ("ekf", 50, False), ("cv", 0, False), ("ekf", 0, True)])
def test_other_configurations_export_and_equal_casadi_bit_for_bit(fns, params, repo, tmp_path, kind, latency, heading):
    fw = build_firmware(fns, kind, latency, heading)
    libs = _exported(fw, repo, tmp_path)
    frames, truth = drive(3000, seed=5, latency=latency, period=50 if not heading else 5)
    ref = casadi_run(fw, fw.initial_state(truth[0]), frames, params)
    got = c_run(libs["double"], truth[0], frames, params)
    assert np.array_equal(bits(got[0]), bits(ref[0])) and np.array_equal(bits(got[1]), bits(ref[1]))


def test_float_build_stays_within_its_bound_and_keeps_P_symmetric_positive_definite(packaged, params):
    """1e5 samples (100 s) of the lab suite, float32 against the double build (= CasADi, above)."""
    fw, libs = packaged
    frames, truth = drive(100_000, seed=1)
    md, _ = c_run(libs["double"], truth[0], frames, params)
    mf, sf = c_run(libs["float"], truth[0], frames, params)
    pos = np.abs(mf[:, :2] - md[:, :2]).max(axis=1)
    print(f"\nfloat32 vs double: position {pos.max():.3g} m over 1e5 samples, {pos[:10_000].max():.3g} m over 1e4; "
          f"heading {np.abs(mf[:, 2] - md[:, 2]).max():.3g} rad; wheel speeds {np.abs(mf[:, 3:] - md[:, 3:]).max():.3g} rad/s")
    assert pos.max() <= FLOAT_POS_BOUND_100S and pos[:10_000].max() <= FLOAT_POS_BOUND_10S
    assert np.abs(mf[:, 2] - md[:, 2]).max() <= FLOAT_HEADING_BOUND
    assert np.abs(mf[:, 3:] - md[:, 3:]).max() <= FLOAT_SPEED_BOUND
    sl = fw.slices()["P"]
    P = sf[:, sl].reshape(-1, fw.n_xi, fw.n_xi)
    assert np.array_equal(P, np.swapaxes(P, 1, 2))  # bitwise symmetric, every sample
    lam = np.linalg.eigvalsh(P).min(axis=1)
    print(f"smallest eigenvalue of P in float32: {lam.min():.3g}")
    assert lam.min() > 0


# -- the API under bad input -----------------------------------------------------------------


def _kept(est) -> bytes:
    """The bytes of the state that must survive a refusal: x, the rings' head and the params."""
    return est.kept_bytes()


def _started(est, params):
    """An estimator a few samples in, with a fix fused."""
    frames, truth = drive(12, seed=6)
    assert est.init(truth[0], params) == WMR_OK
    for f in frames[:11]:
        assert est.step(f, DT)[0] == WMR_OK
    return frames[11]


@pytest.mark.parametrize("precision", ["double", "float"])
def test_non_finite_frames_bad_flags_and_bad_dt_are_refused_with_the_state_unchanged(packaged, params, precision):
    est = packaged[1][precision]
    good = _started(est, params)
    good[6] = 1.0
    cases = []
    for i in range(6):
        for bad in (np.nan, np.inf, -np.inf):
            f = good.copy()
            f[i] = bad
            cases.append((f, DT, None))
    cases += [(good, dt, None) for dt in (np.nan, np.inf, -np.inf, 0.0, -0.0, -1e-3)]
    cases += [(good, DT, flag) for flag in (2, -1, 7, 2**31 - 1, -(2**31))]
    for f, dt, flag in cases:
        before = _kept(est)
        status, _ = est.step(f, dt, flag)
        assert status == WMR_ERR_INPUT, (f, dt, flag)
        assert _kept(est) == before
    status, meas = est.step(good, DT)  # and it carries on as if nothing had happened
    assert status == WMR_OK and np.isfinite(meas).all()


@pytest.mark.parametrize("precision", ["double", "float"])
def test_a_lost_fix_may_hold_anything(packaged, params, precision):
    """fix_valid = 0: the fix's fields are not read, NaN and inf included."""
    fw, est = packaged[0], packaged[1][precision]
    good = _started(est, params)
    good[6] = 0.0
    x0 = est.state()
    status, ref = est.step(good, DT)
    assert status == WMR_OK
    for bad in (np.nan, np.inf, -1e300):
        est.set_state(x0, fw.latency, fw.n_core)
        f = good.copy()
        f[3:6] = bad
        status, meas = est.step(f, DT)
        assert status == WMR_OK and np.array_equal(meas, ref)


@pytest.mark.parametrize("precision", ["double", "float"])
def test_null_pointers_and_bad_init_are_refused(packaged, params, precision):
    est = packaged[1][precision]
    _started(est, params)
    lib, before = est.lib, _kept(est)
    frame, meas = est.Frame(), (est.real * 5)()
    assert lib.wmr_estimator_step(None, ctypes.byref(frame), DT, meas) == WMR_ERR_INPUT
    assert lib.wmr_estimator_step(est._state, None, DT, meas) == WMR_ERR_INPUT
    assert lib.wmr_estimator_step(est._state, ctypes.byref(frame), DT, None) == WMR_ERR_INPUT
    assert _kept(est) == before
    pose, p = (est.real * 3)(0, 0, 0), (est.real * len(params))(*params)
    assert lib.wmr_estimator_init(None, pose, p) == WMR_ERR_INPUT
    assert lib.wmr_estimator_init(est._state, None, p) == WMR_ERR_INPUT
    assert lib.wmr_estimator_init(est._state, pose, None) == WMR_ERR_INPUT
    # Each parameter non-finite or negative; the output gain outside (0, 1]; no observer bandwidth.
    bad_values = [(0, np.nan), (1, -1e-3), (2, np.inf), (3, -np.inf), (4, -1e-9), (5, np.nan), (6, -1.0), (7, -0.5),
                  (8, 0.0), (8, 1.5), (8, np.inf), (9, 0.0), (9, -80.0)]
    for i, bad in bad_values:
        q = list(params)
        q[i] = bad
        assert est.init([0, 0, 0], q) == WMR_ERR_INPUT, (i, bad)
    assert est.init([0, np.nan, 0], params) == WMR_ERR_INPUT
    assert _kept(est) == before


@pytest.mark.parametrize("precision", ["double", "float"])
def test_fuzzed_finite_frames_never_give_nan_and_a_refused_step_changes_nothing(packaged, params, precision):
    """10^4 frames of every magnitude (1e-30 to 1e30, encoder jumps, dt from 1e-9 to 10 s): each step
    either succeeds with a finite measurement and state or is refused (WMR_ERR_OUTPUT) unchanged."""
    fw, libs = packaged
    est, rng = libs[precision], np.random.default_rng(7)
    _started(est, params)
    refused = 0
    for k in range(10_000):
        scale = rng.choice([1e-30, 1e-3, 1.0, 1e3, 1e15, 1e30])
        f = scale * rng.standard_normal(7)
        f[6] = rng.integers(0, 2)
        dt = float(rng.choice([1e-9, 1e-3, 0.1, 10.0]))
        before = _kept(est)
        status, meas = est.step(f, dt)
        if status == WMR_OK:
            assert np.isfinite(meas).all() and np.isfinite(est.state()).all()
        else:
            assert status == WMR_ERR_OUTPUT
            assert _kept(est) == before
            refused += 1
        if k % 100 == 99 or not np.isfinite(est.state()).all():  # back to a robot now and then
            _started(est, params)
    print(f"\n{precision}: {refused} of 10^4 fuzzed steps refused as non-finite")
