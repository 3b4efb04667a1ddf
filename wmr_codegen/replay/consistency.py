"""The figures estimator papers report: RMS errors, and NEES and NIS against their chi-square bands.

For a consistent filter (Bar-Shalom, Li and Kirubarajan, "Estimation with Applications to
Tracking and Navigation", 5.4): the normalised innovation squared of each fix,
NIS = nu' S^-1 nu, is chi-square with m degrees of freedom (m = 2 for position fixes, 3 with
a heading); the normalised estimation error squared of the pose, NEES = e' P_pose^-1 e with
e = estimate - truth at the EKF's own time, chi-square with 3. Reported per sample, as the
share inside the two-sided 95 % interval (0.95 expected), and, for the NIS, whose successive
values a consistent filter makes independent, as the time average against the 95 % band of
chi-square(K m) / K over K fixes. Successive NEES are correlated (the state carries over), so
their mean gets no band; it is compared with its expectation, 3.
"""
from __future__ import annotations

import numpy as np
from scipy.stats import chi2

LEVEL = 0.95


def band(dof: float, level: float = LEVEL) -> tuple[float, float]:
    """The two-sided `level` interval of chi-square(dof)."""
    a = (1 - level) / 2
    return float(chi2.ppf(a, dof)), float(chi2.ppf(1 - a, dof))


def wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def nis_figures(nis: np.ndarray, dof: int) -> dict:
    """The gate's inputs, every fix the firmware saw (fused, rejected or a reset); a NIS that is not
    finite (S singular: fixes of zero deviation on a collapsed covariance) is counted, not averaged."""
    finite = np.isfinite(nis)
    undefined, nis = int(np.sum(~finite)), nis[finite]
    k = int(nis.size)
    if k == 0:
        return {"nis_count": 0, "nis_undefined_count": undefined, "nis_dof": dof}
    lo, hi = band(dof)
    avg_lo, avg_hi = (b / k for b in band(k * dof))
    mean = float(np.mean(nis))
    return {"nis_count": k, "nis_undefined_count": undefined, "nis_dof": dof, "nis_mean": mean, "nis_median": float(np.median(nis)), "nis_max": float(np.max(nis)),
            "nis_inside_95": float(np.mean((nis >= lo) & (nis <= hi))), "nis_band_95": [lo, hi],
            "nis_mean_band_95": [avg_lo, avg_hi], "nis_mean_consistent": bool(avg_lo <= mean <= avg_hi)}


# A covariance's smallest eigenvalue is resolved only above the rounding of its entries (Weyl: an
# eigenvalue moves by at most the perturbation's norm, eps times the largest): NEES is defined where
# it exceeds RESOLVED times that, its own error then at most 1 %.
RESOLVED = 100.0


def positive_definite(P: np.ndarray, eps: float = float(np.finfo(np.float64).eps)) -> np.ndarray:
    """(n,): which of the (n, 3, 3) symmetric matrices, computed with machine epsilon `eps`, are
    positive definite beyond their rounding: the smallest eigenvalue above RESOLVED eps times the largest."""
    out = np.zeros(P.shape[0], bool)
    fin = np.all(np.isfinite(P), axis=(1, 2))
    if fin.any():
        ev = np.linalg.eigvalsh(P[fin])
        out[fin] = ev[:, 0] > RESOLVED * eps * np.abs(ev).max(axis=1)
    return out


def nees(xi_pose: np.ndarray, P_pose: np.ndarray, truth: np.ndarray, eps: float = float(np.finfo(np.float64).eps)) -> np.ndarray:
    """Per sample: e' P^-1 e for e = xi_pose - truth (3, n), heading wrapped; P_pose (n, 3, 3), computed
    with machine epsilon eps. NaN without truth, and where P is not positive definite beyond its rounding
    (`positive_definite`; a fix of zero deviation leaves the position's variance 0, in float32 of either
    sign): e' P^-1 e is not defined there."""
    e = xi_pose - truth
    e[2] = wrap(e[2])
    out = np.full(e.shape[1], np.nan)
    ok = np.all(np.isfinite(e), axis=0) & positive_definite(P_pose, eps)
    if ok.any():
        sol = np.linalg.solve(P_pose[ok], e[:, ok].T[:, :, None])[:, :, 0]
        out[ok] = np.einsum("ij,ij->i", e[:, ok].T, sol)
    return out


def nees_figures(values: np.ndarray, undefined: int = 0) -> dict:
    """values: the NEES of each sample (NaN: none); undefined: the samples with truth whose P was not positive definite."""
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"nees_count": 0, "nees_undefined_samples": undefined}
    lo, hi = band(3)
    return {"nees_count": int(v.size), "nees_undefined_samples": undefined, "nees_dof": 3, "nees_mean": float(np.mean(v)), "nees_median": float(np.median(v)),
            "nees_inside_95": float(np.mean((v >= lo) & (v <= hi))), "nees_band_95": [lo, hi]}


def rms_errors(meas: np.ndarray, truth: np.ndarray) -> dict:
    """RMS of the present estimate against the truth at the same times: position (planar distance, m), heading (rad)."""
    d = meas[:3] - truth
    d[2] = wrap(d[2])
    ok = np.all(np.isfinite(d), axis=0)
    if not ok.any():
        return {"rms_position_error": None, "rms_heading_error": None, "max_position_error": None, "error_samples": 0}
    dist = np.hypot(d[0, ok], d[1, ok])
    with np.errstate(over="ignore"):  # a diverged double estimate's square is inf: the verdict says so
        rms = float(np.sqrt(np.mean(dist**2)))
    return {"rms_position_error": rms, "rms_heading_error": float(np.sqrt(np.mean(d[2, ok] ** 2))),
            "max_position_error": float(dist.max()), "error_samples": int(ok.sum())}
