"""`Estimator`: one of the two EKFs of derive/estimator.py with its defaults, and a reference run.

kind "slip": the slip-aware EKF, xi = [x_M, y_M, theta, b, s, eta', a] (the slip
kinematics (1)-(3), the gyro offset b, the mean longitudinal slip s and the lateral
slip eta'); the encoders and the gyro are its input u = [dphi_R, dphi_L, omega_g].
kind "cv": the generic constant-velocity EKF, xi = [x_M, y_M, theta, v, omega]; the
same sensors are its twist measurement [r (dphi_R + dphi_L) / (2 dt), omega_g].
Both are corrected by absolute fixes [x_M, y_M] or [x_M, y_M, theta].

`run` is the reference for the tests: the emitted CasADi functions step by step
(backend "casadi"), or the same recursion in numpy (backend "numpy") at a chosen
dtype, so that float32 can be emulated with every matrix operation rounded to float32,
and with the plain covariance update (I - KH) P for comparison. docs/DECISIONS.md,
section "Estimator", states every default value.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np

from wmr_codegen.estimator.functions import Buffered, EstimatorFunctions, load_functions
from wmr_codegen.estimator.settings import Q_BIAS, Q_LATERAL, Q_SLIP, Q_SLIP_RATE  # the random walks' defaults

DEG = math.pi / 180.0
LAB_CPR = 4096
LAB_GYRO_DENSITY = 0.014 * DEG  # rad/s/sqrt(Hz), the packaged lab suite
# robot_localization's default process_noise_covariance for x, y, yaw, vx, vyaw (per second).
RL_PROCESS_NOISE = (0.05, 0.05, 0.06, 0.025, 0.02)
# Initial standard deviations: position (m), heading (rad), b (rad/s), s and eta' (m/s);
# v (m/s) and omega (rad/s) of the generic filter.
SIGMA0_POS, SIGMA0_HEADING, SIGMA0_BIAS, SIGMA0_SLIP, SIGMA0_SLIP_RATE = 0.01, 0.05, 0.5 * DEG, 1.0, 1.0
SIGMA0_V, SIGMA0_OMEGA = 1.0, 1.0

Form = Literal["joseph", "plain", "plain_mirrored"]
_SELECT = {"pos": [0, 1], "pose": [0, 1, 2], "twist": [3, 4]}


def initial_covariance(kind: str) -> np.ndarray:
    """P0 of the slip-aware ("slip") or the generic ("cv") filter: DECISIONS section 13's sigmas."""
    if kind == "slip":
        return np.diag(np.array([SIGMA0_POS, SIGMA0_POS, SIGMA0_HEADING, SIGMA0_BIAS, SIGMA0_SLIP, SIGMA0_SLIP,
                                 SIGMA0_SLIP_RATE]) ** 2)
    return np.diag(np.array([SIGMA0_POS, SIGMA0_POS, SIGMA0_HEADING, SIGMA0_V, SIGMA0_OMEGA]) ** 2)


def encoder_sigma(cpr: int) -> float:
    """Standard deviation of one quantised increment as white noise: (2 pi / cpr) / sqrt(12)."""
    return (2.0 * math.pi / cpr) / math.sqrt(12.0)


def wrap(d: np.ndarray) -> np.ndarray:
    """Into (-pi, pi], as the emitted innovation: d - 2 pi ceil((d - pi) / (2 pi))."""
    return d - 2 * np.pi * np.ceil((d - np.pi) / (2 * np.pi))


def mirror_upper(P: np.ndarray) -> np.ndarray:
    return np.triu(P) + np.triu(P, 1).T


def fix_covariance(sigma_pos: float, sigma_heading: float | None = None) -> np.ndarray:
    """R of a fix: diag(sigma_pos^2, sigma_pos^2[, sigma_heading^2])."""
    d = [sigma_pos**2] * 2 + ([] if sigma_heading is None else [sigma_heading**2])
    return np.diag(d)


@dataclass(frozen=True)
class Run:
    """States and covariances at samples 0..n (after the update of each sample)."""

    xi: np.ndarray  # (n+1, nx)
    P: np.ndarray  # (n+1, nx, nx)
    innovations: list[np.ndarray] = field(default_factory=list)


@dataclass(frozen=True)
class Estimator:
    """One EKF: the emitted functions, the initial state and covariance, the noise inputs."""

    kind: Literal["slip", "cv"]
    functions: EstimatorFunctions
    xi0: np.ndarray
    P0: np.ndarray
    q_params: np.ndarray  # slip: [sigma_enc, N_g, q_b, q_s, q_eta, q_a]; cv: per-second Q diagonal
    sensor_noise: np.ndarray  # [sigma_enc, N_g] of the encoders and the gyro

    @classmethod
    def slip_aware(
        cls, functions: EstimatorFunctions | str | Path | None = None, *, cpr: int = LAB_CPR,
        gyro_density: float = LAB_GYRO_DENSITY, q_b: float = Q_BIAS, q_s: float = Q_SLIP, q_eta: float = Q_LATERAL,
        q_a: float = Q_SLIP_RATE, pose0: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> "Estimator":
        """The slip-aware EKF with the sensors' noise (encoder cpr, gyro density) and the random walks."""
        fns = functions if isinstance(functions, EstimatorFunctions) else load_functions(functions)
        noise = np.array([encoder_sigma(cpr), gyro_density])
        P0 = initial_covariance("slip")
        xi0 = np.array([*pose0, 0.0, 0.0, 0.0, 0.0])
        return cls("slip", fns, xi0, P0, np.array([*noise, q_b, q_s, q_eta, q_a]), noise)

    @classmethod
    def constant_velocity(
        cls, functions: EstimatorFunctions | str | Path | None = None, *, cpr: int = LAB_CPR,
        gyro_density: float = LAB_GYRO_DENSITY, process_noise: tuple[float, ...] = RL_PROCESS_NOISE,
        pose0: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> "Estimator":
        """The generic EKF with robot_localization's default process noise unless given."""
        fns = functions if isinstance(functions, EstimatorFunctions) else load_functions(functions)
        P0 = initial_covariance("cv")
        xi0 = np.array([*pose0, 0.0, 0.0])
        return cls("cv", fns, xi0, P0, np.array(process_noise, dtype=float), np.array([encoder_sigma(cpr), gyro_density]))

    def with_initial(self, xi0: np.ndarray | None = None, P0: np.ndarray | None = None) -> "Estimator":
        return replace(self, xi0=self.xi0 if xi0 is None else np.asarray(xi0, float), P0=self.P0 if P0 is None else np.asarray(P0, float))

    # -- one step with the emitted functions ------------------------------------------
    def propagate(self, xi: np.ndarray, P: np.ndarray, u: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Over one sample with u = [dphi_R, dphi_L, omega_g]: predict (and, for "cv", the twist update)."""
        return _CasadiSteps(self).propagate(xi, P, u, dt)

    def correct(self, xi: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The update by a fix z = [x, y] or [x, y, theta]; returns xi+, P+ and the innovation."""
        return _CasadiSteps(self).correct(xi, P, z, R)

    # -- the reference run ---------------------------------------------------------------
    def run(
        self, encoder_angles: np.ndarray, gyro: np.ndarray, fixes: np.ndarray | None, dt: float,
        R_fix: np.ndarray | None = None, *, backend: Literal["casadi", "numpy"] = "casadi",
        dtype: type = np.float64, form: Form = "joseph",
    ) -> Run:
        """Filter a recording of n samples.

        encoder_angles (n+1, 2): measured wheel angles phi_R, phi_L at the samples (rad);
        gyro (n,): the gyro's mean rate over each sample (rad/s); fixes (n+1, 2 or 3): a
        fix at sample k in row k, NaN rows where there is none (None: no fixes);
        R_fix: the fixes' covariance. Sample k is predicted from sample k-1 and then
        corrected by its fix. backend "numpy" runs the recursion in `dtype` with the
        covariance `form` ("plain": (I - KH) P unsymmetrised; "plain_mirrored": its upper
        triangle mirrored); backend "casadi" calls the emitted functions in double.
        """
        angles = np.asarray(encoder_angles, float)
        gyro = np.asarray(gyro, float).reshape(-1)
        n = gyro.size
        if angles.shape != (n + 1, 2):
            raise ValueError(f"encoder_angles must be ({n + 1}, 2) for {n} gyro samples, got {angles.shape}")
        if backend == "casadi" and (dtype is not np.float64 or form != "joseph"):
            raise ValueError("the emitted functions run in double with the Joseph form; use backend='numpy'")
        u = np.column_stack([np.diff(angles, axis=0), gyro])
        has_fix = np.zeros(n + 1, bool) if fixes is None else ~np.isnan(np.asarray(fixes, float)).any(axis=1)
        step = _NumpySteps(self, dtype, form) if backend == "numpy" else _CasadiSteps(self)
        xi, P = self.xi0.astype(dtype), self.P0.astype(dtype)
        xs, Ps, nus = np.empty((n + 1, xi.size), dtype), np.empty((n + 1, *P.shape), dtype), []
        for k in range(n + 1):
            if k > 0:
                xi, P = step.propagate(xi, P, u[k - 1], dt)
            if has_fix[k]:
                z = np.asarray(fixes[k], float)
                xi, P, nu = step.correct(xi, P, z, R_fix)
                nus.append(nu)
            xs[k], Ps[k] = xi, P
        return Run(xs, Ps, nus)


class _CasadiSteps:
    """The emitted functions in double, on buffers (functions.Buffered)."""

    def __init__(self, est: Estimator) -> None:
        self.est = est
        self.calls: dict[str, Buffered] = {}

    def call(self, name: str, *args) -> list[np.ndarray]:
        if name not in self.calls:
            self.calls[name] = Buffered(self.est.functions[name])
        return self.calls[name](*args)

    def propagate(self, xi, P, u, dt):
        e = self.est
        if e.kind == "slip":
            return tuple(self.call("ekf_predict", xi, P, u, e.q_params, dt))
        xi, P = self.call("cv_predict", xi, P, e.q_params, dt)
        z, R = self.call("cv_twist", u, e.sensor_noise, dt)
        return tuple(self.call("cv_update_twist", xi, P, z, R)[:2])

    def correct(self, xi, P, z, R):
        name = f"{'ekf' if self.est.kind == 'slip' else 'cv'}_update_{'pos' if len(z) == 2 else 'pose'}"
        return tuple(self.call(name, xi, P, z, R)[:3])


class _NumpySteps:
    """The same recursion in numpy at `dtype`: the model's f, F, G, Q (and the twist) from the
    emitted *_model functions, evaluated in double and rounded to dtype; every operation of
    the covariance, the gain and the correction in dtype."""

    def __init__(self, est: Estimator, dtype: type, form: Form) -> None:
        self.est, self.dt, self.form = est, dtype, form
        self.call = _CasadiSteps(est).call

    def _c(self, x) -> np.ndarray:
        return np.asarray(x, dtype=float).astype(self.dt)

    def propagate(self, xi, P, u, dt):
        e, t = self.est, self.dt
        if e.kind == "slip":
            xn, F, _, Q = (self._c(a) for a in self.call("ekf_model", xi, u, e.q_params, dt))
            return xn, mirror_upper(F @ P @ F.T + Q).astype(t)
        xn, F, Q = (self._c(a) for a in self.call("cv_model", xi, e.q_params, dt))
        P = mirror_upper(F @ P @ F.T + Q).astype(t)
        z, R = (self._c(a) for a in self.call("cv_twist", u, e.sensor_noise, dt))
        return self._update(xn, P, z, R, _SELECT["twist"], ())[:2]

    def correct(self, xi, P, z, R):
        rows = _SELECT["pos" if len(z) == 2 else "pose"]
        return self._update(xi, P, z.astype(self.dt), np.asarray(R, float).astype(self.dt), rows, (2,) if len(z) == 3 else ())

    def _update(self, xi, P, z, R, rows, angles):
        t = self.dt
        n = xi.size
        H = np.zeros((len(rows), n), t)
        H[np.arange(len(rows)), rows] = 1
        nu = z - H @ xi
        for i in angles:
            nu[i] = wrap(nu[i]).astype(t)
        S = mirror_upper(H @ P @ H.T + R).astype(t)
        K = np.linalg.solve(S, (P @ H.T).T).T.astype(t)  # K = P H^T S^-1, S symmetric
        xi = (xi + K @ nu).astype(t)
        A = (np.eye(n, dtype=t) - K @ H).astype(t)
        if self.form == "joseph":
            P = mirror_upper((A @ P) @ A.T + (K @ R) @ K.T)
        elif self.form == "plain":
            P = A @ P
        else:
            P = mirror_upper(A @ P)
        return xi, P.astype(t), nu
