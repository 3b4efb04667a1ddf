"""The compiled closed loop: one sample (controller step, then the plant over dt) in C.

One closed-loop sample is the controller step of Fig. 6 on the (noisy)
measurement, the actuator clip, and CasADi's RK4 of the plant (5) over dt with
the held torque. It is an SX function of

  z     = [x (5), mem (controller memory), k (sample index)]
  noise = the sensor noise added to the measured pose and wheel speeds at k
  theta = [plant parameters (Table 1 keys), slip scale, tau_dist (2), tau_max, steady_state_from]

so that a sweep over masses, slips, disturbances, noise or actuator limits
needs no regeneration. The plant takes theta; the controller keeps the nominal
model it was built on (the mismatch a real robot has).

Two horizons are built on it with `mapaccum`/`fold`:
- `full`: every sample's outputs (what `simulate` writes);
- `metrics`: the figures of summary.json accumulated inside the loop
  (running maxima, sums and counts over the steady-state window), so that a
  sweep run returns a few dozen numbers instead of 18 MB.

Both are code-generated into one C file, compiled once with the system C
compiler into the user's cache directory (keyed by the SHA-256 of the source
and the compiler command) and loaded back with `casadi.external` (double only:
CasADi would load a float build without complaint and return garbage); runs
call the same library through ctypes on numpy buffers (see _CFunction). Without
a C compiler the same functions run in CasADi's virtual machine, and one line
on stderr says so.
"""
from __future__ import annotations

from collections.abc import Mapping

import ctypes
import dataclasses
import hashlib
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from wmr_codegen.controller.core import Controller, desired_velocity_function
from wmr_codegen.model import Model
from wmr_codegen.cbuild import find_compiler
from wmr_codegen.sim.plant import parametric_functions, rk4_step
from wmr_codegen.sim.runner import SimResult, _sampled_result
from wmr_codegen.sim.scenario import Scenario

BACKENDS = ("auto", "compiled", "sx")
CFLAGS = ["-O2", "-fPIC", "-shared", "-ffp-contract=off"]  # no FMA contraction: the C equals the VM
BLOCK = 100  # samples per inner fold of the metrics horizon: its work vector stays small (no page faults per call)
DBL_MAX = float(np.finfo(float).max)
NOISE_ROWS = 5  # x_M, y_M, theta, phi_R', phi_L'

# Layout of the in-loop accumulator (see metrics.py and results.py for the definitions).
_ACC = [
    ("alive", 1, 1.0), ("n_ok", 1, 0.0), ("ss_max_e", 2, 0.0), ("ss_sum_e2", 2, 0.0), ("n_ss", 1, 0.0),
    ("peak_abs", 2, -1.0), ("peak_val", 2, 0.0), ("max_cmd", 1, 0.0), ("n_sat_strict", 1, 0.0),
    ("zeta1_min", 1, 1e300), ("n_zeta1_le0", 1, 0.0), ("vd_max", 1, 0.0), ("last_gains", 3, 0.0),
    ("ss_peak", 2, 0.0), ("ss_clipped", 1, 0.0), ("tv_sum", 2, 0.0), ("g0", 2, 0.0), ("n_clipped", 1, 0.0),
    ("clip_sc", 2, 0.0), ("ss_sc", 2, 0.0), ("prev_tau", 2, 0.0), ("prev_clipped", 1, 0.0),
]
ACC: dict[str, slice] = {}
_i = 0
for _name, _len, _ in _ACC:
    ACC[_name] = slice(_i, _i + _len)
    _i += _len
N_ACC = _i
ACC0 = np.concatenate([np.full(n, v) for _, n, v in _ACC])


def cache_dir() -> Path:
    """Where compiled closed loops live: $WMR_CODEGEN_CACHE, else the user's cache directory."""
    env = os.environ.get("WMR_CODEGEN_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or (
        os.path.join(os.environ.get("LOCALAPPDATA", ""), "wmr-codegen") if sys.platform == "win32" else
        os.path.expanduser("~/Library/Caches") if sys.platform == "darwin" else os.path.expanduser("~/.cache")
    )
    return Path(base) / "wmr-codegen" / "closed-loop"


class _CFunction:
    """A function of the compiled library, called through ctypes on numpy buffers.

    The same library that casadi.external loads, called without CasADi's
    numpy -> DM conversion (which costs more than the run for a 5 x 40 000
    noise input) and with the GIL released, so Python threads run runs in
    parallel. Each call gets its own work arrays: the generated code is
    reentrant.
    """

    def __init__(self, lib: ctypes.CDLL, name: str, n_out: list[int]):
        self.f = getattr(lib, name)
        self.f.restype = ctypes.c_int
        self.f.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        sizes = [ctypes.c_longlong() for _ in range(4)]
        work = getattr(lib, f"{name}_work")
        work.restype = ctypes.c_int
        if work(*[ctypes.byref(v) for v in sizes]) != 0:
            raise RuntimeError(f"{name}_work failed")
        self.sz_arg, self.sz_res, self.sz_iw, self.sz_w = (int(v.value) for v in sizes)
        self.n_out, self.name = n_out, name

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        ins = [np.ascontiguousarray(a, dtype=float) for a in args]
        outs = [np.empty(n) for n in self.n_out]
        arg = (ctypes.c_void_p * max(self.sz_arg, len(ins)))(*[a.ctypes.data for a in ins])
        res = (ctypes.c_void_p * max(self.sz_res, len(outs)))(*[o.ctypes.data for o in outs])
        iw = np.empty(max(self.sz_iw, 1), dtype=np.int64)
        w = np.empty(max(self.sz_w, 1))
        if self.f(arg, res, iw.ctypes.data, w.ctypes.data, 0) != 0:
            raise RuntimeError(f"{self.name} returned an error")
        return outs


@dataclass(frozen=True)
class RunInputs:
    """What one run sets at run time; None keeps the scenario's (or the model's) value."""

    params: dict[str, float] | None = None  # the plant's parameter table (Table 1 keys)
    slip_scale: float = 1.0  # factor on every slip signal of (31)
    tau_dist: tuple[float, float] | None = None  # N m
    noise: tuple[float, float, float] = (0.0, 0.0, 0.0)  # std: position (m), heading (rad), wheel speed (rad/s)
    seed: int = 0  # of the sensor noise
    initial_pose: tuple[float, float, float] | None = None
    tau_max: float | None = None  # N m per wheel, 0 = no limit


def noise_matrix(noise: tuple[float, float, float], seed: int, n: int) -> np.ndarray:
    """5 x n sensor noise: column k is added to [x_M, y_M, theta, phi_R', phi_L'] at sample k.

    Gaussian, independent per sample and channel, from numpy's default_rng(seed):
    n x 5 standard normals in row order, scaled by [pos, pos, heading, speed, speed].
    """
    scale = np.array([noise[0], noise[0], noise[1], noise[2], noise[2]], dtype=float)
    if not np.any(scale):
        return np.zeros((NOISE_ROWS, n))
    return (np.random.default_rng(seed).standard_normal((n, NOISE_ROWS)) * scale).T


def _all_finite(v: ca.SX) -> ca.SX:
    flag = ca.SX(1)
    for i in range(v.numel()):
        flag = ca.logic_and(flag, ca.fabs(v[i]) <= DBL_MAX)  # false for inf and NaN
    return flag


def _where(cond: ca.SX, a: ca.SX, b: ca.SX) -> ca.SX:
    """Element-wise cond ? a : b for vectors (casadi.if_else takes a scalar condition)."""
    return ca.vertcat(*(ca.if_else(cond[i], a[i], b[i]) for i in range(cond.numel())))


class ClosedLoop:
    """The parametric closed loop of one (model, controller, scenario, rate), built once, run many times."""

    def __init__(self, model: Model, controller: Controller, scenario: Scenario, rate: float = 1000.0,
                 substeps: int = 1, backend: str = "auto"):
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS} (got {backend!r})")
        self.model, self.controller, self.scenario = model, controller, scenario
        self.rate, self.dt, self.substeps = rate, 1.0 / rate, substeps
        self.n = int(round(scenario.duration * rate))
        self.times = np.arange(self.n) * self.dt
        fns, self.param_keys = parametric_functions(model)
        self.n_par = len(self.param_keys)
        self.n_theta = self.n_par + 5
        self.n_w = 2 + 2 * controller.config.n_sigma
        self._build_sample(fns)
        self._build_horizons()
        self.compile_s = 0.0
        self.library: Path | None = None
        self.backend = "sx"
        self._batch_cache: dict = {}
        if backend != "sx":
            cc = find_compiler()
            if cc is None:
                if backend == "compiled":
                    raise RuntimeError("no C compiler (cc, gcc or clang, or $CC) for the compiled closed loop")
                print("wmr-codegen: no C compiler found; the closed loop runs in CasADi's SX virtual machine (slower)", file=sys.stderr)
            else:
                self._load_compiled(cc)

    # -- the symbolic sample ------------------------------------------------------
    def _build_sample(self, fns: dict[str, ca.Function]) -> None:
        ctl, sc, dt = self.controller, self.scenario, self.dt
        n_par = self.n_par
        x, mem, k = ca.SX.sym("x", 5), ca.SX.sym("mem", ctl.n_mem), ca.SX.sym("k")
        noise, th = ca.SX.sym("noise", NOISE_ROWS), ca.SX.sym("theta", self.n_theta)
        tau_max, ss_from = th[n_par + 3], th[n_par + 4]
        t = k * dt  # equals numpy's arange(n) * dt bit for bit
        ref = sc.ref(t)
        tau, mem_next, diag = ctl.step(x + noise, ref, mem, dt)
        # The recorded e is the true tracking error (from the plant's pose), not the noisy one the
        # controller sees; without noise they are the same numbers.
        _, e_true = desired_velocity_function(self.model, ctl.config)(x[:3], ref[:2], ref[2:], mem[0])
        diag = ca.vertcat(e_true, diag[2:])
        applied = ca.if_else(tau_max > 0, ca.fmin(ca.fmax(tau, -tau_max), tau_max), tau)

        def xdot(xx, uu, tt, p):
            return fns["xdot"](p[:n_par], xx, uu, p[n_par] * sc.slip_values(tt), p[n_par] * sc.slip_values(tt, 1), p[n_par + 1 : n_par + 3])

        plant = rk4_step(xdot, n_par + 3, dt, self.substeps)
        x_next = plant(x, applied, t, th[: n_par + 3])
        y = ca.vertcat(x, tau, applied, diag, mem[: self.n_w])
        z, z_next = ca.vertcat(x, mem, k), ca.vertcat(x_next, mem_next, k + 1)
        self.n_z, self.n_y = z.numel(), y.numel()
        self.plant_step = plant

        # The accumulator: the definitions of metrics.torque_metrics and results.summarize, sample by sample.
        A = ca.SX.sym("acc", N_ACC)
        g = lambda name: A[ACC[name]]  # noqa: E731
        alive = ca.logic_and(g("alive") > 0.5, _all_finite(y))
        ss = t >= ss_from
        limited = tau_max > 0
        e, zeta1, vd = diag[0:2], diag[8], diag[4:6]
        gains = ca.vertcat(mem[0], mem[1], ca.sqrt(ca.sumsqr(mem[2 : self.n_w])))
        abs_a, abs_t = ca.fabs(applied), ca.fabs(tau)
        clipped = ca.logic_and(limited, ca.logic_or(abs_t[0] >= tau_max, abs_t[1] >= tau_max))
        sat_strict = ca.logic_and(limited, ca.logic_or(abs_t[0] > tau_max, abs_t[1] > tau_max))
        had_prev, ss_prev = g("n_ok") > 0, g("n_ss") > 0
        flip = ca.sign(applied) * ca.sign(g("prev_tau")) < 0  # np.sign: zero has no sign
        new = {
            "alive": alive,
            "n_ok": g("n_ok") + 1,
            "ss_max_e": ca.if_else(ss, ca.fmax(g("ss_max_e"), ca.fabs(e)), g("ss_max_e")),
            "ss_sum_e2": g("ss_sum_e2") + ca.if_else(ss, e**2, ca.SX.zeros(2)),
            "n_ss": g("n_ss") + ss,
            "peak_abs": _where(abs_a > g("peak_abs"), abs_a, g("peak_abs")),
            "peak_val": _where(abs_a > g("peak_abs"), applied, g("peak_val")),
            "max_cmd": ca.fmax(g("max_cmd"), ca.mmax(abs_t)),
            "n_sat_strict": g("n_sat_strict") + sat_strict,
            "zeta1_min": ca.fmin(g("zeta1_min"), zeta1),
            "n_zeta1_le0": g("n_zeta1_le0") + (zeta1 <= 0),
            "vd_max": ca.fmax(g("vd_max"), ca.mmax(ca.fabs(vd))),
            "last_gains": gains,
            "ss_peak": ca.if_else(ss, ca.fmax(g("ss_peak"), abs_a), g("ss_peak")),
            "ss_clipped": g("ss_clipped") + ca.logic_and(ss, clipped),
            "tv_sum": g("tv_sum") + ca.if_else(ca.logic_and(ss, ss_prev), ca.fabs(applied - g("prev_tau")), ca.SX.zeros(2)),
            "g0": ca.if_else(ca.logic_and(ss, ca.logic_not(ss_prev)), ca.vertcat(gains[1], gains[0]), g("g0")),
            "n_clipped": g("n_clipped") + clipped,
            "clip_sc": g("clip_sc") + ca.logic_and(ca.logic_and(had_prev, ca.logic_or(clipped, g("prev_clipped") > 0.5)), flip),
            "ss_sc": g("ss_sc") + ca.logic_and(ca.logic_and(ss, ss_prev), flip),
            "prev_tau": applied,
            "prev_clipped": clipped,
        }
        A_new = ca.vertcat(*(new[name] for name, _, _ in _ACC))
        # A sample that is not finite (or comes after one) leaves the figures as they were:
        # they are those of the run up to where it stopped, as simulate would report it.
        A_next = ca.if_else(alive, A_new, ca.vertcat(0, A[1:]))
        za, za_next = ca.vertcat(z, A), ca.vertcat(z_next, A_next)
        self.n_za = za.numel()
        # What depends on theta alone (the plant's parameter arithmetic) is computed once per run,
        # not once per sample; shared subexpressions are computed once per sample.
        (z_next, y, za_next), q_syms, q_exprs = ca.extract_parametric([z_next, y, za_next], th)
        q = ca.vertcat(*q_syms)
        self.n_q = q.numel()
        self.derived = ca.Function("wmr_cl_derived", [th], [ca.vertcat(*q_exprs)], ["theta"], ["q"])
        z_next, y, za_next = ca.cse([z_next, y, za_next])
        self.sample = ca.Function("wmr_cl_sample", [z, noise, th, q], [z_next, y], ["z", "noise", "theta", "q"], ["z_next", "y"])
        self.sample_acc = ca.Function("wmr_cl_sample_acc", [za, noise, th, q], [za_next], ["za", "noise", "theta", "q"], ["za_next"])

    def _build_horizons(self) -> None:
        n = self.n
        Z0, N, TH = ca.MX.sym("z0", self.n_z), ca.MX.sym("noise", NOISE_ROWS, n), ca.MX.sym("theta", self.n_theta)
        _, Y = self.sample.mapaccum(n)(Z0, N, TH, self.derived(TH))
        self.full_fn = ca.Function("wmr_cl_full", [Z0, N, TH], [Y], ["z0", "noise", "theta"], ["y"])
        ZA0, NA = ca.MX.sym("za0", self.n_za), ca.MX.sym("noise", NOISE_ROWS, n)
        Q = self.derived(TH)
        self.metrics_fn = ca.Function("wmr_cl_metrics", [ZA0, NA, TH], [self._fold(self.sample_acc, ZA0, NA, TH, Q)],
                                      ["za0", "noise", "theta"], ["za"])
        # Without noise (most runs) the loop has no noise input: nothing of size n crosses into it.
        za, th, q = (self.sample_acc.sx_in(i) for i in (0, 2, 3))
        clean = ca.Function("wmr_cl_sample_acc_clean", [za, th, q], [self.sample_acc(za, ca.SX.zeros(NOISE_ROWS), th, q)])
        self.metrics_clean_fn = ca.Function("wmr_cl_metrics_clean", [ZA0, TH], [self._fold(clean, ZA0, None, TH, Q)],
                                            ["za0", "theta"], ["za"])

    def _fold(self, f: ca.Function, za: ca.MX, noise: ca.MX | None, th: ca.MX, q: ca.MX) -> ca.MX:
        """za after n samples: f folded over blocks of BLOCK samples (small work vectors), then the rest."""
        blocks, rest = divmod(self.n, BLOCK)
        cut = [0, blocks * BLOCK, self.n] if blocks and rest else [0, self.n]
        parts = ca.horzsplit(noise, cut) if noise is not None else [None, None]
        if blocks:
            args = [za, parts[0], th, q] if noise is not None else [za, th, q]
            za = f.fold(BLOCK).fold(blocks)(*args)
        if rest:
            args = [za, parts[-1], th, q] if noise is not None else [za, th, q]
            za = f.fold(rest)(*args)
        return za

    # -- compile, cache, load --------------------------------------------------------
    def c_source(self) -> str:
        cg = ca.CodeGenerator("wmr_closed_loop.c", {"with_header": False})
        cg.add(self.full_fn)
        cg.add(self.metrics_fn)
        cg.add(self.metrics_clean_fn)
        return cg.dump()

    def _load_compiled(self, cc: str) -> None:
        src = self.c_source()
        cmd = [cc, *CFLAGS]
        key = hashlib.sha256((src + "\0" + " ".join([Path(cc).name, *cmd[1:]]) + "\0" + ca.__version__).encode()).hexdigest()[:24]
        directory = cache_dir()
        lib = directory / f"wmr_closed_loop_{key}.so"
        if not lib.exists():
            directory.mkdir(parents=True, exist_ok=True)
            t0 = time.perf_counter()
            with tempfile.TemporaryDirectory(dir=directory, prefix=".build-") as tmp:
                c_file, out = Path(tmp) / "wmr_closed_loop.c", Path(tmp) / "lib.so"
                c_file.write_text(src)
                proc = subprocess.run([*cmd, "-o", str(out), str(c_file), "-lm"], capture_output=True, text=True)
                if proc.returncode != 0:
                    raise RuntimeError(f"compiling the closed loop failed: {' '.join(cmd)}\n{proc.stderr[-2000:]}")
                os.replace(out, lib)  # atomic: concurrent workers never load a half-written library
            self.compile_s = time.perf_counter() - t0
        self.library = lib
        # casadi.external loads the same library (double only: a float build would load and
        # return garbage); runs call it through ctypes on numpy buffers (see _CFunction).
        self.external = {name: ca.external(name, str(lib)) for name in ("wmr_cl_full", "wmr_cl_metrics", "wmr_cl_metrics_clean")}
        if self.external["wmr_cl_full"].size_out(0) != (self.n_y, self.n):
            raise RuntimeError(f"{lib}: unexpected output size; delete it to rebuild")
        c = ctypes.CDLL(str(lib))
        self._c = {"full": _CFunction(c, "wmr_cl_full", [self.n_y * self.n]),
                   "metrics": _CFunction(c, "wmr_cl_metrics", [self.n_za]),
                   "metrics_clean": _CFunction(c, "wmr_cl_metrics_clean", [self.n_za])}
        self.backend = "compiled"

    # -- inputs ----------------------------------------------------------------------------
    def theta(self, run: RunInputs) -> np.ndarray:
        params = dict(self.model.params)
        if run.params:
            unknown = set(run.params) - set(params)
            if unknown:
                raise KeyError(f"unknown plant parameters {sorted(unknown)} (known: {', '.join(self.param_keys)})")
            params.update(run.params)
        sc = self.scenario
        dist = sc.tau_dist if run.tau_dist is None else run.tau_dist
        tau_max = sc.tau_max if run.tau_max is None else run.tau_max
        return np.array([*(params[k] for k in self.param_keys), run.slip_scale, *dist, tau_max, sc.steady_state_from], dtype=float)

    def z0(self, run: RunInputs) -> np.ndarray:
        pose = self.scenario.initial_pose if run.initial_pose is None else run.initial_pose
        return np.r_[np.asarray(pose, float), self.scenario.initial_wheel_speeds, self.controller.mem0, 0.0]

    def noise(self, run: RunInputs) -> np.ndarray:
        return noise_matrix(run.noise, run.seed, self.n)

    # -- runs ----------------------------------------------------------------------------
    def run_full(self, run: RunInputs = RunInputs()) -> SimResult:
        """Every sample of one run, as runner.simulate_sampled returns it."""
        th, z0, nz = self.theta(run), self.z0(run), self.noise(run)
        t0 = time.perf_counter()
        if self.backend == "compiled":
            Y = self._c["full"](z0, nz.T, th)[0].reshape(self.n, self.n_y).T  # CasADi is column-major
        else:
            Y = np.array(self.full_fn(z0, nz, th))
        wall = time.perf_counter() - t0
        res = _sampled_result(Y, self.times, self.controller, wall, "sampled",
                              {"rate": self.rate, "substeps": self.substeps, "controller_impl": "casadi", "backend": self.backend})
        return res

    def _batch_fn(self, size: int, threads: int, noisy: bool):
        key = (size, threads, noisy)
        if key not in self._batch_cache:
            f = self.metrics_fn if noisy else self.metrics_clean_fn
            self._batch_cache[key] = f if size == 1 else f.map(size, "thread", threads) if threads > 1 else f.map(size)
        return self._batch_cache[key]

    def run_metrics(self, runs: list[RunInputs], threads: int = 1) -> list[dict]:
        """The summary figures of each run, accumulated inside the loop (no time series)."""
        if not runs:
            return []
        R = len(runs)
        TH = np.column_stack([self.theta(r) for r in runs])
        ZA = np.column_stack([np.r_[self.z0(r), ACC0] for r in runs])
        if self.backend == "compiled":
            def one(j: int) -> np.ndarray:
                r = runs[j]
                if any(r.noise):  # n x 5 in row order is CasADi's column-major 5 x n
                    return self._c["metrics"](ZA[:, j], self.noise(r).T, TH[:, j])[0]
                return self._c["metrics_clean"](ZA[:, j], TH[:, j])[0]

            if threads > 1 and R > 1:
                with ThreadPoolExecutor(max_workers=threads) as pool:
                    cols = list(pool.map(one, range(R)))
            else:
                cols = [one(j) for j in range(R)]
            out = np.column_stack(cols)
            return [self.figures(out[self.n_z :, j], TH[:, j]) for j in range(R)]
        if any(any(r.noise) for r in runs):
            out = self._batch_fn(R, threads, True)(ZA, np.hstack([self.noise(r) for r in runs]), TH)
        else:
            out = self._batch_fn(R, threads, False)(ZA, TH)
        out = np.array(out).reshape(self.n_za, R)
        return [self.figures(out[self.n_z :, j], TH[:, j]) for j in range(R)]

    # -- accumulator -> summary.json figures --------------------------------------------------
    def figures(self, acc: np.ndarray, theta: np.ndarray) -> dict:
        """The keys of results.summarize (and metrics.torque_metrics) from the accumulator."""
        a = {name: acc[s] for name, s in ACC.items()}
        t = self.times
        n_ok, n_ss = int(round(a["n_ok"][0])), int(round(a["n_ss"][0]))
        tau_max, ss_from = float(theta[self.n_par + 3]), float(theta[self.n_par + 4])
        limited = tau_max > 0
        stopped = n_ok < self.n
        out: dict = {
            "status": "stopped" if stopped else "ok",
            "message": f"non-finite state at t = {t[n_ok]:.4f} s" if stopped else "",
            "t_reached": float(t[max(n_ok - 1, 0)]) if stopped else float(t[-1]),
            "duration": self.scenario.duration,
            "steady_state_from": ss_from,
        }
        has, ss_has = n_ok > 0, n_ss > 0
        out["steady_state_max_abs_e"] = a["ss_max_e"].tolist() if ss_has else None
        out["rms_e"] = np.sqrt(a["ss_sum_e2"] / n_ss).tolist() if ss_has else None
        out["peak_tau"] = a["peak_val"].tolist() if has else None
        out["max_abs_tau"] = float(a["peak_abs"].max()) if has else None
        out["peak_tau_commanded"] = float(a["max_cmd"][0]) if has else None
        out["saturated_fraction"] = float(a["n_sat_strict"][0] / n_ok) if limited and has else None
        out["zeta1_min"] = float(a["zeta1_min"][0]) if has else None
        out["zeta1_crossed_zero"] = bool(a["n_zeta1_le0"][0] > 0) if has else None
        out["v_d_max_abs"] = float(a["vd_max"][0]) if has else None
        g = a["last_gains"]
        out["final_Gamma_hat"], out["final_gamma_hat"], out["final_W_hat_fro"] = (float(g[0]), float(g[1]), float(g[2])) if has else (None,) * 3
        tm = dict.fromkeys(("steady_state_peak_abs_tau", "steady_state_saturated_fraction", "tau_variation", "gain_drift",
                            "kinematic_gain_drift", "clipped_fraction", "clipped_sign_changes_per_s", "steady_state_sign_changes_per_s"))
        if has:
            span = float(t[n_ok - 1] - t[0]) + (float(t[1] - t[0]) if n_ok > 1 else 0.0)
            if limited:
                tm["clipped_fraction"] = float(a["n_clipped"][0] / n_ok)
                tm["clipped_sign_changes_per_s"] = (a["clip_sc"] / span).tolist() if span > 0 else [0.0, 0.0]
            else:
                tm["clipped_fraction"], tm["clipped_sign_changes_per_s"] = 0.0, [0.0, 0.0]
            if ss_has:
                k0 = n_ok - n_ss
                tm["steady_state_peak_abs_tau"] = a["ss_peak"].tolist()
                if limited:
                    tm["steady_state_saturated_fraction"] = float(a["ss_clipped"][0] / n_ss)
                tm["tau_variation"] = (a["tv_sum"] / (n_ss - 1)).tolist() if n_ss > 1 else [0.0, 0.0]
                ss_span = float(t[n_ok - 1] - t[k0]) + (float(t[1] - t[0]) if n_ok > 1 else 0.0)
                tm["steady_state_sign_changes_per_s"] = (a["ss_sc"] / ss_span).tolist() if ss_span > 0 else [0.0, 0.0]
                for key, g0, g1 in (("gain_drift", a["g0"][0], g[1]), ("kinematic_gain_drift", a["g0"][1], g[0])):
                    g0, g1 = float(g0), float(g1)
                    tm[key] = (g1 - g0) / abs(g0) if g0 != 0 else (0.0 if g1 == g0 else float("inf"))
        out.update(tm)
        return out




@dataclass
class Run:
    """One closed loop: every sample (`result`), its summary.json figures, and what set it up."""

    result: SimResult
    summary: dict
    scenario: Scenario  # with the run's tau_max, tau_dist and initial pose
    inputs: RunInputs
    loop: ClosedLoop = field(repr=False)


_LOOPS: dict[tuple, ClosedLoop] = {}


def _neutral(scenario: Scenario) -> Scenario:
    """The scenario with its run-time inputs zeroed: the closed loop's code does not depend on them."""
    return scenario.replace(tau_max=0.0, tau_dist=(0.0, 0.0), initial_pose=(0.0, 0.0, 0.0), source="")


def closed_loop(model: Model, controller: Controller, scenario: Scenario, rate: float = 1000.0, backend: str = "auto") -> ClosedLoop:
    """A ClosedLoop for (model, controller configuration, scenario signals, rate), built once per process."""
    import json

    key = (str(model.source), tuple(sorted(model.params.items())), json.dumps(controller.config.to_dict(), sort_keys=True),
           _neutral(scenario), float(rate), backend)
    if key not in _LOOPS:
        _LOOPS[key] = ClosedLoop(model, controller, _neutral(scenario), rate=rate, backend=backend)
    return _LOOPS[key]


def effective_scenario(scenario: Scenario, run: RunInputs) -> Scenario:
    """The scenario as the run sees it (its limit, disturbance and initial pose)."""
    changes: dict = {}
    if run.tau_max is not None:
        changes["tau_max"] = float(run.tau_max)
    if run.tau_dist is not None:
        changes["tau_dist"] = tuple(float(v) for v in run.tau_dist)
    if run.initial_pose is not None:
        changes["initial_pose"] = tuple(float(v) for v in run.initial_pose)
    return scenario.replace(**changes) if changes else scenario


def resolved_inputs(scenario: Scenario, run: RunInputs) -> RunInputs:
    """`run` with every None replaced by the scenario's value, so that it no longer depends on a default."""
    sc = effective_scenario(scenario, run)
    return dataclasses.replace(run, tau_max=sc.tau_max, tau_dist=sc.tau_dist, initial_pose=sc.initial_pose)


def run_one(model: Model, controller: Controller, scenario: Scenario, run: RunInputs = RunInputs(),
            rate: float = 1000.0, backend: str = "auto") -> Run:
    """One closed loop with every sample, on the compiled (or SX) parametric loop."""
    from wmr_codegen.sim.results import summarize

    loop = closed_loop(model, controller, scenario, rate, backend)
    run = resolved_inputs(scenario, run)
    sc = effective_scenario(scenario, run)
    res = loop.run_full(run)
    res.meta.update({"slip_scale": run.slip_scale, "seed": run.seed, "noise_position": run.noise[0],
                     "noise_heading": run.noise[1], "noise_wheel_speed": run.noise[2], "c": model.params["c"]})
    return Run(res, summarize(res, sc), sc, run, loop)


def _api_number(value, key: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    """A keyword of the Python API: a finite real, positive or non-negative if asked."""
    from wmr_codegen.tomlio import number

    if isinstance(value, np.generic):  # numpy scalars are welcome
        value = value.item()
    return number(value, "wmr_codegen.simulate", key, positive=positive, nonnegative=nonnegative)


def simulate(
    scenario: str | Path | Scenario = "example1",
    *,
    controller: str | None = None,
    config: str | Path | None = None,
    model: str | Path | Model | None = None,
    params: dict[str, float] | str | Path | None = None,
    slip_scale: float = 1.0,
    noise: tuple[float, float, float] = (0.0, 0.0, 0.0),
    seed: int = 0,
    tau_max: float | None = None,
    tau_dist: tuple[float, float] | None = None,
    initial_pose: tuple[float, float, float] | None = None,
    duration: float | None = None,
    rate: float = 1000.0,
    backend: str = "auto",
) -> Run:
    """The Python twin of `wmr-codegen simulate` (sampled mode): one closed loop, every sample.

    scenario: example1, example2, a scenario TOML or a Scenario. controller
    overrides the configuration's law. model: a directory `generate` wrote (the
    plant and the controller then both come from it). params: the plant's
    parameter table (a dict of Table 1 keys, or a TOML file); the controller
    keeps the model's. slip_scale multiplies the slips of (31); noise is the
    standard deviation of the measurement noise on position (m), heading (rad)
    and wheel speeds (rad/s), drawn from `seed`. Returns a Run: `.result`
    (every sample) and `.summary` (the figures of summary.json).
    """
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.params import load_params, validate_params
    from wmr_codegen.sim.scenario import load_scenario

    # The same checks as the command line, naming the keyword.
    _api_number(slip_scale, "slip_scale", nonnegative=True)
    _api_number(rate, "rate", positive=True)
    for name, value in (("tau_max", tau_max), ("duration", duration)):
        if value is not None:
            _api_number(value, name, positive=name == "duration", nonnegative=True)
    for v in noise:
        _api_number(v, "noise", nonnegative=True)
    for name, vec in (("tau_dist", tau_dist), ("initial_pose", initial_pose)):
        for v in vec or ():
            _api_number(v, name)
    if isinstance(params, Mapping):
        params = validate_params(params, "wmr_codegen.simulate(params=...)")
    m = model if isinstance(model, Model) else Model.load(model)
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if duration is not None:
        sc = sc.replace(duration=float(duration), steady_state_from=min(sc.steady_state_from, float(duration) / 2))
    cfg = load_config(config)
    if controller:
        cfg = cfg.replace(law=controller)
    plant = load_params(params) if isinstance(params, (str, Path)) else params
    run = RunInputs(params=dict(plant) if plant else None, slip_scale=float(slip_scale), noise=tuple(float(v) for v in noise),
                    seed=int(seed), tau_max=tau_max, initial_pose=None if initial_pose is None else tuple(initial_pose),
                    tau_dist=None if tau_dist is None else tuple(tau_dist))
    return run_one(m, build_controller(m, cfg), sc, run, rate=rate, backend=backend)
