"""The one loop definition and its compiled lanes: the emitter's semantics, lanes = scalar, the input-keyed cache."""
from __future__ import annotations

import ctypes
import dataclasses
import json
import os
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

from wmr_codegen import Model
from wmr_codegen.cbuild import find_compiler
from wmr_codegen.controller.config import load_config
from wmr_codegen.controller.core import build_controller
from wmr_codegen.sim.loop import definition, lanes_c
from wmr_codegen.sim import compiled
from wmr_codegen.sim.compiled import ClosedLoop, RunInputs
from wmr_codegen.sim.scenario import load_scenario

SPECIAL = [0.0, -0.0, 1.5, -2.25, 3.0, 1e-300, -7.0, float("inf"), float("-inf"), float("nan"), 0.5, 2.0]


@pytest.fixture(scope="module")
def model():
    return Model.load()


@pytest.fixture(scope="module")
def smooth(model):
    return build_controller(model, load_config())


@pytest.fixture(scope="module")
def short():
    return compiled._neutral(load_scenario("example1").replace(duration=1.5, steady_state_from=0.75))


def _every_op() -> ca.Function:
    a, b = ca.SX.sym("a"), ca.SX.sym("b")
    k = ca.SX.sym("k")
    outs = [a + b, a - b, a * b, a / b, -a, a**2, 2 * a, 1 / a, a < b, a <= b, a == b, a != b,
            ca.logic_and(a, b), ca.logic_or(a, b), ca.logic_not(a), ca.if_else(a, b, 0), ca.fabs(a), ca.fmin(a, b),
            ca.fmax(a, b), ca.sign(a), ca.sin(a), ca.cos(a), ca.exp(a), ca.sqrt(a), ca.fabs(a) ** b, ca.fabs(a) ** (1 / 3),
            ca.atan2(a, b), ca.tanh(a), ca.floor(a), a * k + ca.sin(k)]
    return ca.Function("every_op", [ca.vertcat(a, b), k], [ca.vertcat(*outs)])


def _harness(f: ca.Function, lanes: int, vmath: str, tmp, width: int = 4) -> ctypes.CDLL:
    """f emitted on `lanes`, wrapped in run(in, k, out) over one vector of inputs."""
    em = lanes_c.emit_function(f, "fn", lanes, shared=frozenset({1}), vmath=vmath)
    n_in, n_out = f.nnz_in(0), f.nnz_out(0)
    load = "memcpy(&x[j], in + j * LANES, sizeof x[j]);" if lanes > 1 else "x[j] = in[j];"
    store = "memcpy(out + j * LANES, &y[j], sizeof y[j]);" if lanes > 1 else "out[j] = y[j];"
    src = "\n".join([
        "#include <math.h>", "#include <string.h>", lanes_c.prelude(lanes, vmath, width), f"#define LANES {lanes}", em.code,
        f"void run(const double *in, double k, double *out) {{ V x[{n_in}], y[{n_out}]; int j;",
        f"  for (j = 0; j < {n_in}; ++j) {load}", "  fn(x, &k, y);", f"  for (j = 0; j < {n_out}; ++j) {store} }}",
    ])
    c, so = tmp / f"h{lanes}{vmath}.c", tmp / f"h{lanes}{vmath}.so"
    c.write_text(src)
    flags = ["-std=c99"] if lanes == 1 and vmath == "libm" else ["-std=gnu99", "-march=native"]
    subprocess.run([find_compiler(), "-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-math-errno", *flags, "-o", str(so), str(c),
                    *(["-lmvec"] if vmath == "libmvec" else []), "-lm"], check=True)
    lib = ctypes.CDLL(str(so))
    lib.run.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_void_p]
    return lib


@pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler")
@pytest.mark.parametrize("lanes", [1, 4, 8])
def test_every_operation_computes_what_the_sx_virtual_machine_computes(lanes, tmp_path):
    """Special values included (+-0, inf, NaN): equal to the VM, NaN where it gives NaN."""
    f = _every_op()
    lib = _harness(f, lanes, "libm", tmp_path)
    pairs = [(a, b) for a in SPECIAL for b in SPECIAL]
    for i in range(0, len(pairs) - len(pairs) % lanes, lanes):
        chunk = pairs[i : i + lanes]
        inp = np.array([[p[0] for p in chunk], [p[1] for p in chunk]], dtype=float)  # (2, lanes): lanes innermost
        out = np.empty((f.nnz_out(0), lanes))
        lib.run(inp.ctypes.data, 0.7, out.ctypes.data)
        for j, (a, b) in enumerate(chunk):
            ref = np.array(f([a, b], 0.7)).ravel()
            got = out[:, j]
            same = (got == ref) | (np.isnan(got) & np.isnan(ref))
            assert same.all(), (a, b, np.flatnonzero(~same), got[~same], ref[~same])


@pytest.mark.skipif(find_compiler() is None or compiled.native_lanes() < 8, reason="needs a C compiler and AVX-512")
def test_libmvec_lanes_stay_within_4_ulp_of_libm_and_the_scalar_build_equals_them(tmp_path):
    """The scalar build's AVX2 variant on a broadcast value equals the AVX-512 lanes bit for bit."""
    f = _every_op()
    exact, vec = _harness(f, 8, "libm", tmp_path), _harness(f, 8, "libmvec", tmp_path)
    scalar = _harness(f, 1, "libmvec", tmp_path, width=4)
    rng = np.random.default_rng(1)
    for _ in range(2000):
        inp = np.ascontiguousarray(rng.normal(size=(2, 8)) * rng.choice([0.01, 1, 30, 1e3], size=(2, 8)))
        a, b = np.empty((f.nnz_out(0), 8)), np.empty((f.nnz_out(0), 8))
        exact.run(inp.ctypes.data, 0.3, a.ctypes.data)
        vec.run(inp.ctypes.data, 0.3, b.ctypes.data)
        ok = np.isfinite(a)
        assert np.all(np.abs(a[ok] - b[ok]) <= 4 * np.spacing(np.abs(a[ok])))
        for j in range(8):
            one = np.empty(f.nnz_out(0))
            scalar.run(np.ascontiguousarray(inp[:, j]).ctypes.data, 0.3, one.ctypes.data)
            assert np.array_equal(one, b[:, j], equal_nan=True)


def _runs() -> list[RunInputs]:
    rng = np.random.default_rng(5)
    return [RunInputs(params={"m_c": 30.0 * f, "I_w": 0.005 * g}, slip_scale=s, tau_max=30.0, noise=(1e-4 * n, 1e-4 * n, 1e-2 * n), seed=i)
            for i, (f, g, s, n) in enumerate(zip(rng.uniform(0.7, 1.3, 11), rng.uniform(0.7, 1.3, 11), rng.uniform(0, 1.5, 11),
                                                 rng.uniform(0, 1, 11)))]


def _as_array(figures: dict) -> np.ndarray:
    return np.array([v for k in sorted(figures) for v in np.ravel(figures[k] if figures[k] is not None else np.nan)
                     if isinstance(v, (int, float, np.floating)) and not isinstance(v, bool)], dtype=float)


@pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler")
def test_exact_lanes_equal_the_scalar_build_bit_for_bit_whatever_the_batch(model, smooth, short):
    loop = ClosedLoop(model, smooth, short, lanes=8, vmath="libm")
    runs = _runs()
    scalar = loop.run_metrics(runs, lanes=1)
    assert loop.run_metrics(runs, lanes=8) == scalar
    # A run's figures do not depend on its neighbours, its place in the batch or the threads.
    assert loop.run_metrics(runs[::-1], lanes=8, threads=2) == scalar[::-1]
    assert loop.run_metrics(runs[3:4], lanes=8) == scalar[3:4]


@pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler")
# The lab variant (its EKF in libmvec lanes, another compile of the largest loop) is slow: the ideal one
# proves the same vector maths, and test_exact_lanes_equal_the_scalar_build the lab lanes.
@pytest.mark.parametrize("sensors", ["ideal", pytest.param("lab", marks=pytest.mark.slow)])
def test_libmvec_lanes_equal_their_scalar_build_bit_for_bit_and_libm_to_1e_9(model, smooth, short, sensors):
    """The scalar build calls the lanes' vector functions on a broadcast value: the same numbers.

    With the quantised encoders of the lab suite the loop is not continuous in its inputs, so
    only bit-equal builds give a sweep row that a lone rerun reproduces.
    """
    from wmr_codegen.sensors.suite import load_suite

    suite = load_suite(sensors)
    loop = ClosedLoop(model, smooth, short, lanes=8, vmath="libmvec", sensors=suite)
    runs = [dataclasses.replace(r, noise=(0.0, 0.0, 0.0)) for r in _runs()] if not suite.ideal else _runs()
    scalar = loop.run_metrics(runs, lanes=1)
    assert loop.run_metrics(runs, threads=2) == scalar
    if suite.ideal:  # against libm: within 1e-9 on every figure
        exact = ClosedLoop(model, smooth, short, lanes=8, vmath="libm").run_metrics(runs, lanes=1)
        for a, b in zip(exact, scalar):
            x, y = _as_array(a), _as_array(b)
            both = np.isnan(x) & np.isnan(y)
            assert np.all(both | (np.abs(x - y) <= 1e-9 * np.maximum(1.0, np.abs(x))))


@pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler")
def test_a_cache_hit_builds_no_casadi_graph(model, smooth, short, tmp_path, monkeypatch):
    monkeypatch.setenv("WMR_CODEGEN_CACHE", str(tmp_path))
    first = ClosedLoop(model, smooth, short)
    expected = first.run_metrics([RunInputs(tau_max=30.0)]), first.run_full(RunInputs(tau_max=30.0)).x  # scalar and lanes
    monkeypatch.setattr(definition.LoopDefinition, "__init__", lambda *a, **k: pytest.fail("built the loop's graph on a hit"))
    again = ClosedLoop(model, smooth, short)
    assert again.library == first.library
    assert again.run_metrics([RunInputs(tau_max=30.0)]) == expected[0]
    assert np.array_equal(again.run_full(RunInputs(tau_max=30.0)).x, expected[1]) and again.compile_s == 0


@pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler")
# Each damage compiles the loop twice; the default run keeps the foreign library (the lookup checks the
# library's checksum and the sidecar's inputs, both reached by it), -m slow adds the sidecar's damages.
@pytest.mark.parametrize("damage", ["foreign library", *(pytest.param(d, marks=pytest.mark.slow)
                                                         for d in ("stale sidecar", "truncated sidecar", "no sidecar"))])
def test_a_stale_or_foreign_cache_entry_is_never_loaded(model, smooth, short, tmp_path, monkeypatch, damage):
    monkeypatch.setenv("WMR_CODEGEN_CACHE", str(tmp_path))
    good = ClosedLoop(model, smooth, short)
    lib, side = good.library, good.library.with_suffix(".json")
    expected = good.run_full(RunInputs(tau_max=30.0)).x
    if damage == "foreign library":
        # Another loop's library under this key (what a stale build or a copied cache holds).
        other = ClosedLoop(model, build_controller(model, load_config().replace(law="linear")), short.replace(name="other"))
        # A new file, renamed over: the loaded library's pages must not change under this process.
        shutil.copy(other.library, tmp_path / "foreign.so")
        os.replace(tmp_path / "foreign.so", lib)
    elif damage == "stale sidecar":
        meta = json.loads(side.read_text())
        meta["inputs"]["rate"] = 500.0
        side.write_text(json.dumps(meta))
    elif damage == "truncated sidecar":
        side.write_text(side.read_text()[:40])
    else:
        side.unlink()
    again = ClosedLoop(model, smooth, short)
    assert again.compile_s > 0, "the damaged entry was loaded"
    assert np.array_equal(again.run_full(RunInputs(tau_max=30.0)).x, expected)


def test_the_cache_key_follows_every_input(model, smooth, short):
    from wmr_codegen.sim.loop.executors import key_inputs

    cc = find_compiler() or "cc"
    base = key_inputs(model, smooth.config, short, 1000.0, 1, 8, "native", cc)
    variants = [
        key_inputs(model, smooth.config.replace(law="linear"), short, 1000.0, 1, 8, "native", cc),
        key_inputs(model, smooth.config, short.replace(slip=short.slip[::-1]), 1000.0, 1, 8, "native", cc),
        key_inputs(model, smooth.config, short, 500.0, 1, 8, "native", cc),
        key_inputs(model, smooth.config, short, 1000.0, 2, 8, "native", cc),
        key_inputs(model, smooth.config, short, 1000.0, 1, 4, "native", cc),
        key_inputs(model, smooth.config, short, 1000.0, 1, 8, "portable", cc),
        key_inputs(model, smooth.config, short, 1000.0, 1, 8, "native", cc, "libmvec"),
    ]
    from wmr_codegen.sim.loop.library import key_of

    keys = {key_of(v) for v in variants}
    assert key_of(base) not in keys and len(keys) == len(variants)
    # Run-time inputs are not part of it: the duration, the limit, the initial pose.
    assert key_of(key_inputs(model, smooth.config, short.replace(duration=9.0, tau_max=5.0, initial_pose=(1, 2, 3)),
                             1000.0, 1, 8, "native", cc)) == key_of(base)
