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
    """The gate's inputs, every fix the firmware saw (fused, rejected or a reset)."""
    k = int(nis.size)
    if k == 0:
        return {"nis_count": 0, "nis_dof": dof}
    lo, hi = band(dof)
    avg_lo, avg_hi = (b / k for b in band(k * dof))
    mean = float(np.mean(nis))
    return {"nis_count": k, "nis_dof": dof, "nis_mean": mean, "nis_median": float(np.median(nis)), "nis_max": float(np.max(nis)),
            "nis_inside_95": float(np.mean((nis >= lo) & (nis <= hi))), "nis_band_95": [lo, hi],
            "nis_mean_band_95": [avg_lo, avg_hi], "nis_mean_consistent": bool(avg_lo <= mean <= avg_hi)}


def nees(xi_pose: np.ndarray, P_pose: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per sample: e' P^-1 e for e = xi_pose - truth (3, n), heading wrapped; P_pose (n, 3, 3). NaN without truth."""
    e = xi_pose - truth
    e[2] = wrap(e[2])
    out = np.full(e.shape[1], np.nan)
    ok = np.all(np.isfinite(e), axis=0) & np.all(np.isfinite(P_pose), axis=(1, 2))
    if ok.any():
        sol = np.linalg.solve(P_pose[ok], e[:, ok].T[:, :, None])[:, :, 0]
        out[ok] = np.einsum("ij,ij->i", e[:, ok].T, sol)
    return out


def nees_figures(values: np.ndarray) -> dict:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"nees_count": 0}
    lo, hi = band(3)
    return {"nees_count": int(v.size), "nees_dof": 3, "nees_mean": float(np.mean(v)), "nees_median": float(np.median(v)),
            "nees_inside_95": float(np.mean((v >= lo) & (v <= hi))), "nees_band_95": [lo, hi]}


def rms_errors(meas: np.ndarray, truth: np.ndarray) -> dict:
    """RMS of the present estimate against the truth at the same times: position (planar distance, m), heading (rad)."""
    d = meas[:3] - truth
    d[2] = wrap(d[2])
    ok = np.all(np.isfinite(d), axis=0)
    if not ok.any():
        return {"rms_position_error": None, "rms_heading_error": None, "max_position_error": None}
    dist = np.hypot(d[0, ok], d[1, ok])
    return {"rms_position_error": float(np.sqrt(np.mean(dist**2))), "rms_heading_error": float(np.sqrt(np.mean(d[2, ok] ** 2))),
            "max_position_error": float(dist.max()), "error_samples": int(ok.sum())}
