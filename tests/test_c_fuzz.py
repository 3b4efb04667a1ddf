"""The C API under fuzzed, edge and bad inputs: equal to CasADi, never NaN, refusing what it must.

The double build must equal CasADi bit for bit; the float build must stay within the
bound stated in test_c_export.py; finite inputs never give NaN; non-finite inputs, dt <= 0
and steps whose outputs would not be finite give a nonzero status, the safe torque (0)
and unchanged memory. Kahan: over 10^6 steps the float adaptive gains follow double.
"""
from __future__ import annotations


import numpy as np
import pytest

from wmr_codegen import Model
from wmr_codegen.cbuild import load_controller
from wmr_codegen.controller.config import load_config, paper_config_path
from wmr_codegen.controller.core import N_DIAG, build_controller

WMR_OK, WMR_ERR_INPUT, WMR_ERR_OUTPUT = 0, 1, 2
N_FUZZ = 10_000


@pytest.fixture(scope="module")
def ctl():
    return build_controller(Model.load(), load_config())


@pytest.fixture(scope="module")
def libs(ctl, repo):
    c_dir = repo / "generated" / "c"
    return {p: load_controller(c_dir, p, ctl.n_mem, N_DIAG) for p in ("double", "float")}


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    """The paper's laws (no dead zone, no projection): the adaptive gains integrate every |e|."""
    from wmr_codegen.sim.sil import export_c

    model = Model.load()
    ctl = build_controller(model, load_config(paper_config_path()))
    c_dir = export_c(ctl, model, tmp_path_factory.mktemp("paper_c"))
    return ctl, {p: load_controller(c_dir, p, ctl.n_mem, N_DIAG) for p in ("double", "float")}


def raw_step(lib, meas, ref, dt, diag=True):
    """One call of wmr_controller_step_diag: (status, tau, diag); never raises on a status."""
    lib._meas[:] = [float(x) for x in meas]
    lib._ref[:] = [float(x) for x in ref]
    lib._tau[:] = [12345.0, -12345.0]  # so that a refusal must write the safe torque
    status = lib._step(lib._state, lib._meas, lib._ref, float(dt), lib._tau, lib._diag if diag else None)
    return status, np.array(lib._tau[:], dtype=float), np.array(lib._diag[:], dtype=float)


def fuzz_inputs(ctl, n: int, seed: int):
    """n (meas, ref, mem, dt): realistic random ones, and edges (zeta_1 = 0, e = 0, zeros,
    tiny and large magnitudes, large headings, tiny and large dt, extreme adaptive states)."""
    rng = np.random.default_rng(seed)
    c = 0.5
    out = []
    for k in range(n):
        kind = k % 8
        th = rng.uniform(-np.pi, np.pi)
        p_M = rng.uniform(-5, 5, 2)
        zeta = rng.uniform(-3, 3, 2)
        v = rng.uniform(-20, 20, 2)
        pdot = rng.uniform(-1, 1, 2)
        dt = float(rng.choice([1e-3, 1e-2, 1e-6, 1e-9, 0.1]))
        mem = ctl.mem0.copy()
        mem[:2] = rng.uniform(0, 3, 2)
        mem[2:-3] = rng.uniform(-1, 1, mem.size - 5)
        mem[-3:-1] = rng.uniform(-1, 1, 2)
        mem[-1] = rng.integers(0, 2)
        if kind == 1:  # the singularity of h, exactly or nearly
            zeta[0] = rng.choice([0.0, 1e-30, -1e-12, 1e-6])
        elif kind == 2:  # on target: e = 0 or nearly
            zeta = np.array([c, 0.0]) + rng.choice([0.0, 1e-30, 1e-9]) * rng.normal(size=2)
        elif kind == 3:  # everything zero
            p_M, th, zeta, v, pdot = np.zeros(2), 0.0, np.zeros(2), np.zeros(2), np.zeros(2)
        elif kind == 4:  # tiny magnitudes (float32 subnormal range included)
            scale = rng.choice([1e-30, 1e-40, 1e-20])
            p_M, zeta, v, pdot = (scale * rng.normal(size=2) for _ in range(4))
        elif kind == 5:  # large magnitudes
            scale = rng.choice([1e2, 1e3])
            p_M, zeta, v, pdot = (scale * rng.normal(size=2) for _ in range(4))
            th = rng.uniform(-1e4, 1e4)
        elif kind == 6:  # extreme adaptive states
            mem[:2] = rng.choice([0.0, 1e-30, 1e3, 1e5], 2)
            mem[2:-3] = rng.choice([0.0, 1e3, -1e3], mem.size - 5)
        R = np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])
        p_D = p_M + R.T @ zeta
        out.append((np.r_[p_M, th, v], np.r_[p_D, pdot], mem, dt))
    return out


def casadi_batch(ctl, inputs):
    meas = np.array([i[0] for i in inputs]).T
    ref = np.array([i[1] for i in inputs]).T
    mem = np.array([i[2] for i in inputs]).T
    dt = np.array([[i[3] for i in inputs]])
    tau, mem_next, diag = ctl.step.map(len(inputs))(meas, ref, mem, dt)
    return np.array(tau), np.array(mem_next), np.array(diag)


def test_double_build_equals_casadi_bit_for_bit_on_10000_fuzzed_inputs(ctl, libs):
    lib = libs["double"]
    inputs = fuzz_inputs(ctl, N_FUZZ, seed=1)
    tau, mem_next, diag = casadi_batch(ctl, inputs)
    mismatches = []
    for k, (meas, ref, mem, dt) in enumerate(inputs):
        lib.set_mem(mem)
        status, tau_c, diag_c = raw_step(lib, meas, ref, dt)
        finite = np.all(np.isfinite(np.r_[tau[:, k], mem_next[:, k]]))
        if not finite:  # the API refuses what CasADi would return as inf/NaN
            assert status == WMR_ERR_OUTPUT and np.all(tau_c == 0) and np.array_equal(lib.mem(), mem), k
            continue
        assert status == WMR_OK, (k, meas, ref, dt)
        got, want = np.r_[tau_c, lib.mem(), diag_c], np.r_[tau[:, k], mem_next[:, k], diag[:, k]]
        if not np.array_equal(got, want):
            mismatches.append(k)
    assert not mismatches, f"{len(mismatches)} inputs differ from CasADi, first {mismatches[:5]}"


def test_float_build_stays_within_its_stated_bound_and_never_nan_on_fuzzed_inputs(ctl, libs):
    """The bound of test_c_export.py::test_float_build_matches_casadi_within_float_rounding,
    on the float-rounded inputs, wherever the float build's s is within float rounding of
    CasADi's (ds <= 1e-4 max(1, |v_d|)); edge inputs where v_d itself is ill-conditioned
    in float (the guard near zeta_1 = 0 at large |zeta|; about 3 % of these inputs) are
    checked for finiteness only. No finite input is refused or gives a non-finite value."""
    cfg = ctl.config
    lib = libs["float"]
    f32 = lambda x: np.asarray(x, dtype=np.float32).astype(float)  # noqa: E731
    inputs = [tuple(f32(a) for a in i[:3]) + (float(np.float32(i[3])),) for i in fuzz_inputs(ctl, N_FUZZ, seed=2)]
    tau, _, diag = casadi_batch(ctl, inputs)
    checked = 0
    for k, (meas, ref, mem, dt) in enumerate(inputs):
        lib.set_mem(mem)
        status, tau_f, diag_f = raw_step(lib, meas, ref, dt)
        assert status == WMR_OK, k
        assert np.all(np.isfinite(tau_f)) and np.all(np.isfinite(diag_f)) and np.all(np.isfinite(lib.mem())), k
        ds = np.max(np.abs(diag_f[2:4] - diag[2:4, k]))
        if not ds <= 1e-4 * max(1.0, np.max(np.abs(diag[4:6, k]))):
            continue
        scale = np.maximum(1.0, np.abs(tau[:, k]))
        lipschitz = mem[1] / cfg.kappa + max(cfg.K) + 1.0
        bound = 1e-5 * scale + np.array(cfg.K) * 2 ** (1 - cfg.alpha) * ds**cfg.alpha + lipschitz * ds
        assert np.all(np.abs(tau_f - tau[:, k]) <= bound), (k, tau_f, tau[:, k], bound)
        checked += 1
    assert checked >= 0.9 * N_FUZZ, checked


BAD = [np.nan, np.inf, -np.inf]


@pytest.mark.parametrize("precision", ["double", "float"])
def test_non_finite_inputs_and_bad_dt_are_refused_with_zero_torque_and_memory_unchanged(ctl, libs, precision):
    lib = libs[precision]
    meas, ref = np.array([0.1, -0.2, 0.3, 1.0, 2.0]), np.array([1.0, 0.5, 0.4, 0.3])
    lib.reset()
    assert raw_step(lib, meas, ref, 1e-3)[0] == WMR_OK  # started, with some history
    cases = []
    for i in range(5):
        for bad in BAD:
            m = meas.copy()
            m[i] = bad
            cases.append((m, ref, 1e-3))
    for i in range(4):
        for bad in BAD:
            r = ref.copy()
            r[i] = bad
            cases.append((meas, r, 1e-3))
    cases += [(meas, ref, dt) for dt in (*BAD, 0.0, -0.0, -1e-3)]
    for m, r, dt in cases:
        before = lib.mem()
        comp = (lib.real * (2 * lib.n_mem)).from_buffer(lib._state)[lib.n_mem : lib.n_mem + ctl.n_adapt]
        status, tau, _ = raw_step(lib, m, r, dt)
        assert status == WMR_ERR_INPUT, (m, r, dt)
        assert np.all(tau == 0.0), (m, r, dt)
        assert np.array_equal(lib.mem(), before)
        assert list((lib.real * (2 * lib.n_mem)).from_buffer(lib._state)[lib.n_mem : lib.n_mem + ctl.n_adapt]) == list(comp)
    # and the controller carries on as if nothing had happened
    status, tau, _ = raw_step(lib, meas, ref, 1e-3)
    assert status == WMR_OK and np.all(np.isfinite(tau))


@pytest.mark.parametrize("precision", ["double", "float"])
def test_null_pointers_are_refused(ctl, libs, precision):
    lib = libs[precision]
    lib.reset()
    tau = (lib.real * 2)(7.0, 7.0)
    assert lib._step(lib._state, None, lib._ref, 1e-3, tau, None) == WMR_ERR_INPUT
    assert list(tau) == [0.0, 0.0]
    assert lib._step(lib._state, lib._meas, None, 1e-3, tau, None) == WMR_ERR_INPUT
    assert lib._step(None, lib._meas, lib._ref, 1e-3, tau, None) == WMR_ERR_INPUT
    assert lib._step(lib._state, lib._meas, lib._ref, 1e-3, None, None) == WMR_ERR_INPUT


@pytest.mark.parametrize("precision", ["double", "float"])
def test_a_step_with_non_finite_outputs_is_refused_and_memory_unchanged(ctl, libs, precision):
    """Finite inputs and memory whose torque overflows: W_hat near the largest float, and the
    robot on target (e = 0, so v = v_d = 0 sits between the RBF centres and sum sigma > 1)."""
    lib = libs[precision]
    big = 3e38 if precision == "float" else 1.7e308
    mem = ctl.mem0.copy()
    mem[2:-3] = big  # f_hat = W^T sigma sums 21 of them: +inf
    lib.set_mem(mem)
    before = lib.mem()
    status, tau, _ = raw_step(lib, [0, 0, 0, 0, 0], [Model.load().params["c"], 0.0, 0.0, 0.0], 1e-3)
    assert status == WMR_ERR_OUTPUT
    assert np.all(tau == 0.0)
    assert np.array_equal(lib.mem(), before)


# Slow (a million steps): the float build's bound on fuzzed inputs is tested in the default run.
@pytest.mark.slow
def test_float_adaptive_gains_follow_double_over_a_million_steps(paper):
    """Issue 10: in float32 dt H |e| falls below half an ULP of Gamma_hat and a plain sum
    stalls. A synthetic converged loop: M at the origin heading 0, D at (c, e_2) with
    |e_2| ~ 1.5e-4 m, so each step adds dt H |e| <= 2.3e-8 to Gamma_hat ~ 0.5 (half an ULP is
    3e-8). With the Kahan sum, float Gamma_hat and gamma_hat stay within 1e-3 of double.
    The paper's configuration: the smooth default's dead zone would (rightly) stop them."""
    ctl, libs = paper
    n, dt = 1_000_000, 1e-3
    c = Model.load().params["c"]
    k = np.arange(n)
    e2 = (1.5e-4 * (1.0 + 0.5 * np.sin(2 * np.pi * k / 1000.0))).astype(np.float32)
    inc_max = dt * ctl.config.H * float(e2.max())
    assert inc_max < 0.5 * np.spacing(np.float32(ctl.config.Gamma_hat_0)), "the input must be in the stalling regime"
    finals = {}
    for precision, lib in libs.items():
        lib.reset()
        lib._meas[:] = [0.0] * 5
        lib._ref[:] = [float(np.float32(c)), 0.0, 0.0, 0.0]
        step, state, meas, ref, tau = lib._step, lib._state, lib._meas, lib._ref, lib._tau
        e2_list = e2.tolist()
        for j in range(n):
            ref[1] = e2_list[j]
            if step(state, meas, ref, dt, tau, None) != 0:
                raise AssertionError(f"{precision} step {j} refused")
        finals[precision] = lib.mem()[:2]
    grown = finals["double"] - ctl.mem0[:2]
    assert np.all(grown > 0.01 * ctl.mem0[:2]), grown  # the gains did move, in double
    rel = np.abs(finals["float"] - finals["double"]) / np.abs(finals["double"])
    assert np.all(rel <= 1e-3), (finals, rel)


def test_gaussians_are_clamped_so_that_no_subnormal_arises(ctl):
    """Issue 9: Gaussians that underflow made subnormal floats and 5-7x slower steps. The
    exponent of (6) is clamped at -40: sigma_i >= exp(-40), far above FLT_MIN, and an input
    far from every centre gives exactly exp(-40); near the centres nothing changes."""
    import casadi as ca

    from wmr_codegen.controller import laws

    cfg = ctl.config
    x = ca.SX.sym("x", 6)
    sigma = ca.Function("s", [x], [laws.rbf_activations(x, ca.DM(cfg.centres()), cfg.width, ca.DM(cfg.input_scale))])
    far = np.array(sigma(np.full(6, 1e6))).ravel()
    assert far[0] == 1.0 and np.all(far[1:] == np.exp(-40.0))
    assert np.exp(-40.0) > 1e20 * np.finfo(np.float32).tiny
    rng = np.random.default_rng(3)
    for scale in (1e-3, 1.0, 30.0, 1e4):
        s = np.array(sigma.map(200)(rng.normal(size=(6, 200)) * scale))
        assert np.all(s >= np.exp(-40.0))
    near = rng.uniform(-5, 5, (6, 200))  # within the span: the unclamped Gaussian of (6)
    xs = near / np.array(cfg.input_scale)[:, None]
    want = np.exp(-((xs[None, :, :] - cfg.centres()[:, :, None]) ** 2).sum(axis=1) / (2 * cfg.width**2))
    np.testing.assert_allclose(np.array(sigma.map(200)(near))[1:], np.maximum(want, np.exp(-40.0)), rtol=1e-14)


def test_gaussians_by_product_recurrence_equal_the_direct_clamped_formula(ctl):
    """The packaged centres are evenly spaced on the diagonal, so (6) is evaluated with 4
    exponentials and two clamped product chains (the helper inside laws.rbf_activations). It must equal
    exp(max(-|x - xi_i|^2 / (2 psi^2), -40)) on inputs near and far from the line, inside and
    far outside the centres' span, to rounding (1e-13 relative), and never be NaN."""
    import casadi as ca

    from wmr_codegen.controller import laws

    cfg = ctl.config
    x = ca.SX.sym("x", 6)
    expr = laws.rbf_activations(x, ca.DM(cfg.centres()), cfg.width, ca.DM(cfg.input_scale))
    n_exp = sum(1 for k in range(ca.Function("f", [x], [expr]).n_instructions())
                if ca.Function("f", [x], [expr]).instruction_id(k) == ca.OP_EXP)
    assert n_exp == 4  # G, the two chain ends, and the ratio factor
    sigma = ca.Function("s", [x], [expr])
    rng = np.random.default_rng(4)
    scale_in = np.array(cfg.input_scale)[:, None]
    for spread in (1e-3, 0.3, 1.0, 3.0, 10.0, 100.0, 1e6):
        on_line = np.outer(np.ones(6), rng.normal(size=500) * spread) * scale_in
        near = on_line + rng.normal(size=(6, 500)) * 0.2 * scale_in
        for X in (on_line, near, rng.normal(size=(6, 500)) * spread * scale_in):
            xs = X / scale_in
            d2 = ((xs[None, :, :] - cfg.centres()[:, :, None]) ** 2).sum(axis=1)
            want = np.exp(np.maximum(-d2 / (2 * cfg.width**2), -40.0))
            got = np.array(sigma.map(X.shape[1])(X))[1:]
            assert np.all(np.isfinite(got))
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=0)
