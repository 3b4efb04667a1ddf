"""The plant's C export: strict C99, double equals CasADi, float within its bound, same functions as the loop."""
from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pytest

from wmr_codegen import Model
from wmr_codegen.plant_export import plant_functions
from wmr_codegen.sim.plant import model_source, rk4_step

STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic"]
FLOAT = ["-DWMR_USE_FLOAT", "-Wdouble-promotion", "-Wfloat-conversion"]
# float32 bound, relative to the size of the quantity (measured about 1e-6)
FLOAT_REL = 1e-4


@pytest.fixture(scope="module")
def model():
    return Model.load()


@pytest.fixture(scope="module")
def functions(model):
    return plant_functions(model_source(model))


def _load(repo, tmp_path, precision):
    c = repo / "generated" / "c"
    lib = tmp_path / f"libplant_{precision}.so"
    flags = STRICT + (FLOAT if precision == "float" else [])
    subprocess.run(["cc", *flags, "-shared", "-fPIC", "-o", str(lib), str(c / "wmr_plant.c"), str(c / f"wmr_plant_{precision}.c"), "-lm"],
                   check=True, capture_output=True)
    dll = ctypes.CDLL(str(lib))
    real = ctypes.c_float if precision == "float" else ctypes.c_double
    dll.wmr_plant_real_size.restype = ctypes.c_int
    assert dll.wmr_plant_real_size() == ctypes.sizeof(real)
    dll.wmr_plant_step.argtypes = [ctypes.c_void_p] * 6 + [real, ctypes.c_void_p]
    return dll, real


def _arr(real, v):
    return (real * len(v))(*[float(x) for x in v])


def _inputs(rng, model, keys):
    params = [model.params[k] * rng.uniform(0.6, 1.4) for k in keys]
    return (params, rng.normal(size=5) * [3, 3, 3, 10, 10], rng.normal(size=2) * 20, rng.normal(size=3),
            rng.normal(size=3), rng.normal(size=2), 10 ** rng.uniform(-4, -2))


@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_plant_c_equals_casadi(repo, tmp_path, model, functions, precision):
    dll, real = _load(repo, tmp_path, precision)
    xdot, step, keys = functions
    rng = np.random.default_rng(5)
    default = (real * len(keys))()
    dll.wmr_plant_default_params(default)
    np.testing.assert_allclose(list(default), [model.params[k] for k in keys], rtol=1e-7 if precision == "float" else 0)
    worst = 0.0
    for _ in range(1000):
        p, x, tau, s, sr, d, dt = _inputs(rng, model, keys)
        out_x, out_s = (real * 5)(), (real * 5)()
        args = [_arr(real, v) for v in (p, x, tau, s, sr, d)]
        assert dll.wmr_plant_xdot(*args, out_x) == 0
        assert dll.wmr_plant_step(*args, real(dt), out_s) == 0
        ref_x = np.array(xdot(p, x, tau, s, sr, d)).ravel()
        ref_s = np.array(step(p, x, tau, s, sr, d, dt)).ravel()
        got_x, got_s = np.array(out_x[:]), np.array(out_s[:])
        assert np.all(np.isfinite(got_x)) and np.all(np.isfinite(got_s))
        if precision == "double":
            np.testing.assert_allclose(got_x, ref_x, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(got_s, ref_s, rtol=1e-12, atol=1e-12)
        else:
            worst = max(worst, float(np.max(np.abs(got_x - ref_x) / (1 + np.abs(ref_x)))),
                        float(np.max(np.abs(got_s - ref_s) / (1 + np.abs(ref_s)))))
    assert worst <= FLOAT_REL


def test_the_exported_step_is_the_closed_loops_rk4_with_the_inputs_held(model, functions):
    """Same CasADi functions: the export's step equals sim/plant.rk4_step, as the loop uses it, at constant slip."""
    xdot, step, keys = functions
    rng = np.random.default_rng(8)
    for _ in range(50):
        p, x, tau, s, sr, d, dt = _inputs(rng, model, keys)
        loop_step = rk4_step(lambda xx, uu, tt, q: xdot(q[: len(keys)], xx, uu, s, sr, d), len(keys), dt, 1)
        np.testing.assert_allclose(np.array(step(p, x, tau, s, sr, d, dt)).ravel(), np.array(loop_step(x, tau, 0.0, p)).ravel(),
                                   rtol=1e-12, atol=1e-14)
