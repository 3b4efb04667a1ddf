"""The exported C equals the CasADi controller: compiled here, loaded back, compared on many inputs."""
from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest

from wmr_codegen import Model
from wmr_codegen.cbuild import FLOAT_FLAGS, STRICT_FLAGS, CompileError, compiler, load_controller
from wmr_codegen.cexport import c_banner_lines, render_c
from wmr_codegen.controller.config import as_printed_config_path, load_config, paper_config_path
from wmr_codegen.controller.core import N_DIAG, build_controller
from wmr_codegen.generate import tool_versions

CONFIGS = {
    "default": lambda: load_config(),
    "paper": lambda: load_config(paper_config_path()),
    "as-printed": lambda: load_config(as_printed_config_path()),
    "linear": lambda: load_config(paper_config_path()).replace(law="linear"),
    "world": lambda: load_config(paper_config_path()).replace(law="world", v_max=30.0),
}


@pytest.fixture(scope="module")
def model():
    return Model.load()


@pytest.fixture(scope="module")
def exported(model, tmp_path_factory, repo):
    """name -> (CasADi controller, C directory); default is the checked-in generated/c."""
    out = {}
    for name, make in CONFIGS.items():
        ctl = build_controller(model, make())
        if name == "default":
            out[name] = (ctl, repo / "generated" / "c")
            continue
        d = tmp_path_factory.mktemp(f"c_{name}")
        for rel, data in render_c(ctl, c_banner_lines(tool_versions(), "test", ctl.config.law), "test").items():
            (d / rel).parent.mkdir(parents=True, exist_ok=True)
            (d / rel).write_bytes(data)
        out[name] = (ctl, d / "c")
    return out


def sample_inputs(ctl, model, rng, kind: str):
    """One (meas, ref, mem, dt), generic or near a special point: zeta_1 ~ 0, e ~ 0, s ~ 0."""
    c = model.params["c"]
    th = rng.uniform(-np.pi, np.pi)
    p_M = rng.uniform(-5, 5, 2)
    R = np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])
    zeta = rng.uniform(-3, 3, 2)
    if kind == "zeta1~0":
        zeta[0] = rng.choice([0.0, rng.normal() * 1e-6, rng.normal() * 1e-3])
    elif kind == "e~0":
        zeta = np.array([c, 0.0]) + rng.choice([0.0, 1e-9, 1e-4]) * rng.normal(size=2)
    p_D = p_M + R.T @ zeta
    ref = np.r_[p_D, rng.uniform(-1, 1, 2)]
    mem = ctl.mem0.copy()
    mem[:2] = rng.uniform(0, 3, 2)
    mem[2:-3] = rng.uniform(-1, 1, mem.size - 5)
    mem[-3:-1] = rng.uniform(-1, 1, 2)
    mem[-1] = rng.integers(0, 2)
    meas = np.r_[p_M, th, rng.uniform(-20, 20, 2)]
    dt = rng.choice([1e-3, 1e-2, 1e-6])  # dt <= 0 is refused by the C API (test_c_fuzz.py)
    if kind == "s~0":
        diag = np.array(ctl.step(meas, ref, mem, dt)[2]).ravel()
        meas[3:] = diag[4:6] + rng.choice([0.0, 1e-9, 1e-4]) * rng.normal(size=2)
    return meas, ref, mem, float(dt)


KINDS = ["generic", "zeta1~0", "e~0", "s~0"]


def casadi_step(ctl, meas, ref, mem, dt):
    return [np.array(x, dtype=float).ravel() for x in ctl.step(meas, ref, mem, dt)]


@pytest.mark.parametrize("name", list(CONFIGS))
def test_double_build_equals_casadi_on_1000_inputs(exported, model, name):
    ctl, c_dir = exported[name]
    lib = load_controller(c_dir, "double", ctl.n_mem, N_DIAG)
    rng = np.random.default_rng(11)
    worst = 0.0
    for k in range(1000):
        meas, ref, mem, dt = sample_inputs(ctl, model, rng, KINDS[k % 4])
        tau, mem_next, diag = casadi_step(ctl, meas, ref, mem, dt)
        lib.set_mem(mem)
        tau_c, diag_c = lib.step(meas, ref, dt)
        got, want = np.r_[tau_c, lib.mem(), diag_c], np.r_[tau, mem_next, diag]
        assert np.all(np.isfinite(got)), (KINDS[k % 4], meas, ref)
        worst = max(worst, float(np.max(np.abs(got - want) / np.maximum(1.0, np.abs(want)))))
    assert worst <= 1e-12


def test_float_build_matches_casadi_within_float_rounding(exported, model):
    """Float32 against CasADi in double on the same (float-rounded) inputs.

    Tolerance, and why: on generic inputs 1e-5 relative to max(1, |tau|). Near
    s = 0 no float code can meet that: tau contains K |s|^alpha sign(s), which
    is only Hölder continuous, |sgn^a(x) - sgn^a(y)| <= 2^(1-alpha) |x - y|^alpha,
    so the unavoidable rounding ds of s = v - v_d shows up as
    K 2^(1-alpha) ds^alpha, plus a Lipschitz part (gamma_hat/kappa + K + 1) ds
    from the boundary layer and the network. We check that bound with ds
    measured from the float build's own s, and that ds is float rounding of v_d
    (1e-4 of max(1, |v_d|), which includes the conditioning of h near zeta_1 = 0).
    """
    ctl, c_dir = exported["default"]
    cfg = ctl.config
    lib = load_controller(c_dir, "float", ctl.n_mem, N_DIAG)
    f32 = lambda x: np.asarray(x, dtype=np.float32).astype(float)  # noqa: E731
    rng = np.random.default_rng(12)
    generic_worst = 0.0
    for k in range(1000):
        kind = KINDS[k % 4]
        meas, ref, mem, dt = (f32(a) for a in sample_inputs(ctl, model, rng, kind))
        dt = float(dt)
        tau, _, diag = casadi_step(ctl, meas, ref, mem, dt)
        lib.set_mem(mem)
        tau_f, diag_f = lib.step(meas, ref, dt)
        assert np.all(np.isfinite(tau_f)) and np.all(np.isfinite(diag_f))
        ds = np.max(np.abs(diag_f[2:4] - diag[2:4]))
        assert ds <= 1e-4 * max(1.0, np.max(np.abs(diag[4:6]))), (kind, ds)
        err = np.abs(tau_f - tau)
        scale = np.maximum(1.0, np.abs(tau))
        if kind == "generic":
            generic_worst = max(generic_worst, float(np.max(err / scale)))
        lipschitz = mem[1] / cfg.kappa + max(cfg.K) + 1.0
        bound = 1e-5 * scale + np.array(cfg.K) * 2 ** (1 - cfg.alpha) * ds**cfg.alpha + lipschitz * ds
        assert np.all(err <= bound), (kind, err, bound)
    assert generic_worst <= 1e-5


def test_library_of_the_wrong_precision_is_refused(exported):
    ctl, c_dir = exported["default"]
    from wmr_codegen.cbuild import CController, compile_shared

    float_lib = compile_shared(c_dir, "float")
    with pytest.raises(CompileError, match="sizeof\\(wmr_real\\) = 4, expected 8"):
        CController(float_lib, "double", ctl.n_mem, N_DIAG)


def test_no_nan_for_extreme_finite_inputs(exported, model):
    for name in ("default", "as-printed"):
        ctl, c_dir = exported[name]
        for precision in ("double", "float"):
            lib = load_controller(c_dir, precision, ctl.n_mem, N_DIAG)
            c = model.params["c"]
            cases = [
                ([0, 0, 0, 0, 0], [0, 1, 0, 0]),  # zeta_1 = 0 exactly
                ([0, 0, 0, 0, 0], [c, 0, 0, 0]),  # e = 0 exactly, s = 0
                ([1e3, -1e3, 50.0, 1e3, -1e3], [-1e3, 1e3, 10.0, -10.0]),
                ([0, 0, 0, 1e-30, -1e-30], [c, 1e-30, 0, 0]),
            ]
            for meas, ref in cases:
                for dt in (1e-6, 1e-3):
                    lib.reset()
                    for _ in range(3):
                        tau, diag = lib.step(meas, ref, dt)
                        assert np.all(np.isfinite(tau)) and np.all(np.isfinite(diag)), (name, precision, meas, ref)
                        assert np.all(np.isfinite(lib.mem()))


def test_controller_sources_allocate_nothing_and_print_nothing(repo):
    c_dir = repo / "generated" / "c"
    for name in ("wmr_controller.c", "wmr_controller.h", "wmr_step_double.c", "wmr_step_float.c"):
        text = c_dir.joinpath(name).read_text()
        for banned in (r"\bmalloc\b", r"\bcalloc\b", r"\brealloc\b", r"\bfree\s*\(", r"\bprintf\b", r"<stdio.h>", r"<stdlib.h>"):
            assert not re.search(banned, text), f"{name} contains {banned}"
        assert not re.search(r"^\s*static\s+(?!const|int|casadi|inline)\w+\s+\w+\s*(\[|=|;)", text, re.M), f"{name} has mutable global state"


def test_header_says_what_generated_it(repo):
    header = (repo / "generated" / "c" / "wmr_controller.h").read_text()
    assert re.search(r"Generated by wmr-codegen \d+\.\d+\.\d+ \(CasADi 3\.8\.2", header)
    assert re.search(r"SHA-256: [0-9a-f]{64}", header)
    assert re.search(r"Operation count of one step: \d+ arithmetic operations", header)
    ops = int(re.search(r"#define WMR_OP_COUNT (\d+)", header).group(1))
    from wmr_codegen.cexport import arithmetic_operation_count, kernel_function

    ctl = build_controller(Model.load(), load_config())
    assert ops == arithmetic_operation_count(kernel_function(ctl, "double"))


@pytest.mark.parametrize("precision", ["double", "float"])
def test_both_variants_compile_cleanly_under_strict_c99(repo, tmp_path, precision):
    c_dir = repo / "generated" / "c"
    flags = STRICT_FLAGS + (FLOAT_FLAGS if precision == "float" else [])
    kernel = "wmr_step_double.c" if precision == "double" else "wmr_step_float.c"
    for src in ("wmr_controller.c", kernel, "main.c"):
        proc = subprocess.run([compiler(), *flags, "-c", str(c_dir / src), "-o", str(tmp_path / "x.o")], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        assert proc.stderr == "", proc.stderr


# The Makefile (make, make run, make arm) and the example it builds: tests/test_firmware_example.py.


def test_float_kernel_takes_the_cube_root_for_alpha_one_third_and_keeps_powf_otherwise(model):
    from wmr_codegen.cexport import step_source

    third = step_source(build_controller(model, load_config()), "float", "")
    assert "cbrtf(" in third and "powf(" not in third
    assert "pow(" in step_source(build_controller(model, load_config()), "double", "")  # bit-equal to CasADi
    quarter = step_source(build_controller(model, load_config().replace(alpha=0.25)), "float", "")
    assert "powf(" in quarter and "cbrtf(" not in quarter


def test_drop_null_checks_drops_every_test_but_the_kept_results_and_refuses_a_changed_casadi():
    """The one rewrite of the controller's and the estimator's float kernels (cexport.drop_null_checks)."""
    from wmr_codegen.cexport import drop_null_checks

    code = "a0=arg[0]? arg[0][3] : 0;\nif (res[0]!=0) res[0][0]=a0;\nif (res[2]!=0) res[2][1]=a0;\nif (res[12]!=0) res[12][0]=a0;\n"
    out = drop_null_checks(code, keep_results=frozenset({2}))
    assert out == "a0=arg[0][3];\nres[0][0]=a0;\nif (res[2]!=0) res[2][1]=a0;\nres[12][0]=a0;\n"
    assert "if (res[2]" not in drop_null_checks(code)
    with pytest.raises(RuntimeError, match="argument checks have changed"):
        drop_null_checks("a0=arg[0][3];\n")
