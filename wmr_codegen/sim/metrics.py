"""Torque and gain metrics judged the way a motor would, from every sample of a run.

A bound that the actuator clip satisfies ("peak |tau| <= tau_max") holds for any
controller. These figures cannot be fooled by a clip or by a decimated plot:
a +tau_max/-tau_max square wave at the sample rate shows up as a variation of
2 tau_max per sample, as a saturated share near 1 and as 1000 sign changes per
second at 1 kHz. The sweep (sim/sweep.py) accumulates the same definitions
inside its compiled loop; tests compare the two.

Definitions (all at full rate; `ss` is the steady-state window t >= steady_state_from):
- steady_state_peak_abs_tau [R, L]: max over ss of the applied |tau_i|.
- steady_state_saturated_fraction: share of ss samples where any wheel's
  *commanded* |tau_i| >= tau_max (None without a limit).
- tau_variation [R, L]: mean over consecutive ss samples of |tau_k - tau_{k-1}|
  of the applied torque, in N m per sample.
- gain_drift: (gamma_hat(end) - gamma_hat(ss start)) / gamma_hat(ss start), the
  relative growth of the dynamic robust gain of (20) over ss.
  kinematic_gain_drift is the same for Gamma_hat of (15).
- clipped_fraction: share of all samples where any commanded |tau_i| >= tau_max.
- clipped_sign_changes_per_s [R, L]: sign changes of the applied tau_i between
  consecutive samples of which at least one is clipped, divided by the run's
  duration. Closing a gap at full torque has few; a bang-bang chatter has one
  per sample.
- steady_state_sign_changes_per_s [R, L]: sign changes of the applied tau_i in ss,
  per second.
"""
from __future__ import annotations

import numpy as np


def _sign_changes(x: np.ndarray) -> np.ndarray:
    """Boolean (rows, n-1): tau changed sign between samples k-1 and k (zero counts as no sign)."""
    s = np.sign(x)
    return (s[:, 1:] * s[:, :-1]) < 0


def torque_metrics(
    t: np.ndarray,
    tau: np.ndarray,
    tau_applied: np.ndarray,
    gamma_hat: np.ndarray,
    Gamma_hat: np.ndarray,
    tau_max: float,
    steady_state_from: float,
) -> dict:
    """The full-rate metrics of the module docstring; every array has one column per sample."""
    n = t.size
    limited = tau_max > 0
    ss = t >= steady_state_from
    out: dict = {
        "steady_state_peak_abs_tau": None,
        "steady_state_saturated_fraction": None,
        "tau_variation": None,
        "gain_drift": None,
        "kinematic_gain_drift": None,
        "clipped_fraction": None,
        "clipped_sign_changes_per_s": None,
        "steady_state_sign_changes_per_s": None,
    }
    if n == 0:
        return out
    clipped = np.any(np.abs(tau) >= tau_max, axis=0) if limited else np.zeros(n, dtype=bool)
    changes = _sign_changes(tau_applied)
    span = float(t[-1] - t[0]) + (float(t[1] - t[0]) if n > 1 else 0.0)
    if limited:
        out["clipped_fraction"] = float(clipped.mean())
        pair_clipped = clipped[1:] | clipped[:-1]
        out["clipped_sign_changes_per_s"] = (np.sum(changes & pair_clipped, axis=1) / span).tolist() if span > 0 else [0.0, 0.0]
    else:
        out["clipped_fraction"] = 0.0
        out["clipped_sign_changes_per_s"] = [0.0, 0.0]
    if not ss.any():
        return out
    k0 = int(np.argmax(ss))
    out["steady_state_peak_abs_tau"] = np.abs(tau_applied[:, ss]).max(axis=1).tolist()
    if limited:
        out["steady_state_saturated_fraction"] = float(clipped[ss].mean())
    seg = tau_applied[:, k0:]
    out["tau_variation"] = np.abs(np.diff(seg, axis=1)).mean(axis=1).tolist() if seg.shape[1] > 1 else [0.0, 0.0]
    ss_span = float(t[-1] - t[k0]) + (float(t[1] - t[0]) if n > 1 else 0.0)
    out["steady_state_sign_changes_per_s"] = (_sign_changes(seg).sum(axis=1) / ss_span).tolist() if ss_span > 0 else [0.0, 0.0]
    for key, g in (("gain_drift", gamma_hat), ("kinematic_gain_drift", Gamma_hat)):
        g0, g1 = float(g[k0]), float(g[-1])
        out[key] = (g1 - g0) / abs(g0) if g0 != 0 else (0.0 if g1 == g0 else float("inf"))
    return out
