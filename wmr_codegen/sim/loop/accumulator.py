"""The figures of summary.json accumulated inside the loop, sample by sample.

A sweep run returns these few dozen numbers instead of its 18 MB time
series. The definitions are those of `sim.metrics.torque_metrics` and
`sim.results.summarize` (running maxima, sums and counts over the
steady-state window t >= steady_state_from); `figures` turns the final
accumulator back into their keys. `tests/test_compiled.py` shows them equal
to `summarize` of the full series to 1e-9. It also counts the steady-state samples whose v_d the
wheel-speed bound held, and records what went non-finite first where a run stopped, so that
`figures` gives what sim.verdict judges, as `summarize` does.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

DBL_MAX = float(np.finfo(float).max)

# name, length, initial value
_LAYOUT = [
    ("alive", 1, 1.0), ("n_ok", 1, 0.0), ("ss_max_e", 2, 0.0), ("ss_sum_e2", 2, 0.0), ("n_ss", 1, 0.0),
    ("peak_abs", 2, -1.0), ("peak_val", 2, 0.0), ("max_cmd", 1, 0.0), ("n_sat_strict", 1, 0.0),
    ("zeta1_min", 1, 1e300), ("n_zeta1_le0", 1, 0.0), ("vd_max", 1, 0.0), ("last_gains", 3, 0.0),
    ("ss_peak", 2, 0.0), ("ss_clipped", 1, 0.0), ("tv_sum", 2, 0.0), ("g0", 2, 0.0), ("n_clipped", 1, 0.0),
    ("clip_sc", 2, 0.0), ("ss_sc", 2, 0.0), ("prev_tau", 2, 0.0), ("prev_clipped", 1, 0.0),
    ("ss_est2", 2, 0.0),  # steady-state sums of the squared estimate errors: position, heading
    ("ss_vd_capped", 1, 0.0),  # steady-state samples whose v_d the wheel-speed bound held
    ("nonfinite", 1, 0.0),  # what the sample that stopped the run had non-finite first: NONFINITE's index
]
# What went non-finite first at the sample that stopped a run (the state, else the estimate, else
# what the controller put out: its torque, diagnostics or memory); series._sampled_result says the same.
NONFINITE = ("", "state", "estimate", "controller output")
# v_d was capped at a sample when its largest wheel speed is v_max to this relative tolerance: the
# controller's scaling v_d / excess (controller.core) puts it at v_max to a few ULP in double, to a
# few float32 ULP (6e-8) in the float C; an uncapped v_d this close is a sliver. Here, with the
# loop's code (its cache key), and used by sim.verdict for the full series.
CAP_TOLERANCE = 1e-6
ACC: dict[str, slice] = {}
_i = 0
for _name, _len, _ in _LAYOUT:
    ACC[_name] = slice(_i, _i + _len)
    _i += _len
N_ACC = _i
ACC0 = np.concatenate([np.full(n, v) for _, n, v in _LAYOUT])


def all_finite(v: ca.SX) -> ca.SX:
    flag = ca.SX(1)
    for i in range(v.numel()):
        flag = ca.logic_and(flag, ca.fabs(v[i]) <= DBL_MAX)  # false for inf and NaN
    return flag


def _where(cond: ca.SX, a: ca.SX, b: ca.SX) -> ca.SX:
    """Element-wise cond ? a : b for vectors (casadi.if_else takes a scalar condition)."""
    return ca.vertcat(*(ca.if_else(cond[i], a[i], b[i]) for i in range(cond.numel())))


def update(A: ca.SX, t: ca.SX, y_finite: ca.SX, tau: ca.SX, applied: ca.SX, e: ca.SX, vd: ca.SX,
           zeta1: ca.SX, gains: ca.SX, tau_max: ca.SX, ss_from: ca.SX, est2: ca.SX, v_max: float = 0.0,
           culprit: ca.SX | None = None) -> ca.SX:
    """The accumulator after one more sample (gains = [Gamma_hat, gamma_hat, |W_hat|_F];
    est2 = the squared distance of the measured position and the squared wrapped heading error;
    v_max: the controller's wheel-speed bound (compiled in, 0 = none), against which v_d counts as
    capped (CAP_TOLERANCE); culprit: the index into NONFINITE of what is not finite at
    this sample, so that a stopped run says what stopped it)."""
    g = lambda name: A[ACC[name]]  # noqa: E731
    alive = ca.logic_and(g("alive") > 0.5, y_finite)
    ss = t >= ss_from
    limited = tau_max > 0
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
        "ss_est2": g("ss_est2") + ca.if_else(ss, est2, ca.SX.zeros(2)),
        "ss_vd_capped": g("ss_vd_capped") + (ca.logic_and(ss, ca.mmax(ca.fabs(vd)) >= v_max * (1 - CAP_TOLERANCE)) if v_max > 0 else 0),
        "nonfinite": g("nonfinite"),
    }
    A_new = ca.vertcat(*(new[name] for name, _, _ in _LAYOUT))
    # A sample that is not finite (or comes after one) leaves the figures as they were:
    # they are those of the run up to where it stopped, as simulate would report it, and
    # the sample that stops it records what went non-finite first.
    i = ACC["nonfinite"].start
    first = ca.if_else(g("alive") > 0.5, ca.SX(0) if culprit is None else culprit, A[i])
    dead = ca.vertcat(0, A[1:i], first, A[i + 1:])
    return ca.if_else(alive, A_new, dead)


def figures(acc: np.ndarray, times: np.ndarray, duration: float, tau_max: float, ss_from: float, v_max: float) -> dict:
    """The keys of results.summarize (and metrics.torque_metrics) from the final accumulator, before
    the verdict (sim.verdict.judge adds status and message); v_max: the run's wheel-speed bound (0: none)."""
    a = {name: acc[s] for name, s in ACC.items()}
    t, n = times, times.size
    n_ok, n_ss = int(round(a["n_ok"][0])), int(round(a["n_ss"][0]))
    limited = tau_max > 0
    stopped = n_ok < n
    what = (NONFINITE[int(round(a["nonfinite"][0]))] or "state") if stopped else ""
    out: dict = {
        "message": f"non-finite {what} at t = {t[n_ok]:.4f} s" if stopped else "",
        "finished": not stopped,
        "nonfinite": what,
        "t_reached": float(t[max(n_ok - 1, 0)]) if stopped else float(t[-1]),
        "duration": duration,
        "steady_state_from": ss_from,
    }
    has, ss_has = n_ok > 0, n_ss > 0
    out["steady_state_max_abs_e"] = a["ss_max_e"].tolist() if ss_has else None
    est = np.sqrt(a["ss_est2"] / n_ss) if ss_has else (None, None)
    out["estimator_rms_position_error"], out["estimator_rms_heading_error"] = (float(v) for v in est) if ss_has else (None, None)
    out["rms_e"] = np.sqrt(a["ss_sum_e2"] / n_ss).tolist() if ss_has else None
    out["peak_tau"] = a["peak_val"].tolist() if has else None
    out["max_abs_tau"] = float(a["peak_abs"].max()) if has else None
    out["peak_tau_commanded"] = float(a["max_cmd"][0]) if has else None
    out["saturated_fraction"] = float(a["n_sat_strict"][0] / n_ok) if limited and has else None
    out["zeta1_min"] = float(a["zeta1_min"][0]) if has else None
    out["zeta1_crossed_zero"] = bool(a["n_zeta1_le0"][0] > 0) if has else None
    out["v_d_max_abs"] = float(a["vd_max"][0]) if has else None
    out["steady_state_vd_capped_fraction"] = float(a["ss_vd_capped"][0] / n_ss) if v_max > 0 and ss_has else None
    g = a["last_gains"]
    out["final_Gamma_hat"], out["final_gamma_hat"], out["final_W_hat_fro"] = (float(g[0]), float(g[1]), float(g[2])) if has else (None,) * 3
    tm = dict.fromkeys(("steady_state_peak_abs_tau", "steady_state_saturated_fraction", "tau_variation", "gain_drift",
                        "kinematic_gain_drift", "clipped_fraction", "clipped_sign_changes_per_s", "steady_state_sign_changes_per_s"))
    if has:
        step = float(t[1] - t[0]) if n_ok > 1 else 0.0
        span = float(t[n_ok - 1] - t[0]) + step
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
            ss_span = float(t[n_ok - 1] - t[k0]) + step
            tm["steady_state_sign_changes_per_s"] = (a["ss_sc"] / ss_span).tolist() if ss_span > 0 else [0.0, 0.0]
            for key, g0, g1 in (("gain_drift", a["g0"][0], g[1]), ("kinematic_gain_drift", a["g0"][1], g[0])):
                g0, g1 = float(g0), float(g1)
                tm[key] = (g1 - g0) / abs(g0) if g0 != 0 else (0.0 if g1 == g0 else float("inf"))
    out.update(tm)
    return out
