"""What `replay` writes: estimate.csv, innovations.csv, summary.json and figures."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from wmr_codegen.estimator.firmware import DECISION, N_XI
from wmr_codegen.replay.run import Replay, pose_nees

STATE_NAMES = {"ekf": ("x_M", "y_M", "theta", "gyro_bias", "slip", "lateral_slip", "slip_rate"), "cv": ("x_M", "y_M", "theta", "v", "omega")}
# One name per state of each filter, so that estimate.csv's header has a name per column.
if any(len(STATE_NAMES[k]) != N_XI[k] for k in N_XI):
    raise RuntimeError("replay.outputs.STATE_NAMES is out of step with estimator.firmware.N_XI")
_DECISION_NAME = {v: k for k, v in DECISION.items()}


def _table(head: list[str], cols: list[np.ndarray]) -> str:
    data = np.vstack(cols)
    row = ",".join(["%.17g"] * data.shape[0]) + "\n"
    return ",".join(head) + "\n" + "".join(row % tuple(r) for r in data.T.tolist())


def estimate_csv(rp: Replay) -> str:
    """Per sample: the present estimate (what the controller sees), then the EKF's state and its
    covariance's diagonal at the EKF's own time (t - L dt), and with truth the pose NEES."""
    res, g = rp.result, rp.grid
    n = res.meas.shape[1]
    names = STATE_NAMES[rp.kind]
    head = ["t", "x_M", "y_M", "theta", "phidot_R", "phidot_L", "ekf_t", *(f"ekf_{s}" for s in names), *(f"var_{s}" for s in names),
            "fix_decision"]
    cols = [g.t[:n], res.meas, g.t[:n] - g.latency * g.dt, res.xi, res.P_diag, res.report[4]]
    if g.truth is not None:
        ekf_truth = np.full((3, n), np.nan)
        if n > g.latency:
            ekf_truth[:, g.latency:] = g.truth[:, : n - g.latency]
        head += ["true_x", "true_y", "true_theta", "nees_pose"]
        cols += [g.truth[:, :n], pose_nees(res, ekf_truth)]
    return _table(head, cols)


def innovations_csv(rp: Replay) -> str:
    """One row per fix the firmware saw: when, the time it describes, its innovation, NIS and decision."""
    res, g = rp.result, rp.grid
    k = np.flatnonzero(res.report[4] >= 0)
    lines = ["t,fix_time,nu_x,nu_y,nu_theta,nis,decision"]
    for j in k.tolist():
        nu = res.report[:4, j].tolist()
        lines.append(",".join([repr(float(g.t[j])), repr(float(g.fix_time[j])), *map(repr, nu), _DECISION_NAME[int(res.report[4, j])]]))
    return "\n".join(lines) + "\n"


def plot(rp: Replay, out: Path) -> list[str]:
    """trajectory.png, innovations.png and, with truth, errors.png (estimate minus truth with the filter's 3 sigma)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from wmr_codegen.replay.consistency import band, wrap
    from wmr_codegen.sim.envelope import plot_signal

    res, g = rp.result, rp.grid
    n = res.meas.shape[1]
    t = g.t[:n]
    names = []
    fig, ax = plt.subplots(figsize=(6, 5))
    fixes = rp.log.fixes.values
    if fixes.size:
        ax.plot(fixes[:, 0], fixes[:, 1], ".", ms=2, color="0.6", label="fixes")
    if g.truth is not None:
        ax.plot(g.truth[0, :n], g.truth[1, :n], "k--", lw=0.8, label="truth")
    ax.plot(res.meas[0], res.meas[1], lw=0.9, label=f"estimate ({res.engine})")
    resets = res.report[4] == DECISION["reset"]
    if resets.any():
        ax.plot(res.meas[0, resets], res.meas[1, resets], "rx", label="resets")
    ax.set(xlabel="x (m)", ylabel="y (m)", title=f"replay of {Path(rp.log.source).name}", aspect="equal")
    ax.legend(fontsize=8)
    fig.savefig(out / "trajectory.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    names.append("trajectory.png")

    seen = res.report[4] >= 0
    fig, ax = plt.subplots(figsize=(7, 3.4))
    dof = rp.summary.get("nis_dof", 3)
    lo, hi = band(dof)
    for code, style in ((DECISION["fused"], dict(color="C0", s=3)), (DECISION["rejected"], dict(color="C3", s=8, marker="x")),
                        (DECISION["reset"], dict(color="k", s=30, marker="*"))):
        m = res.report[4] == code
        if m.any():
            ax.scatter(t[m], res.report[3, m], label=f"{_DECISION_NAME[code]} ({int(m.sum())})", **style)
    ax.axhspan(lo, hi, color="C2", alpha=0.15, label=f"95 % of chi-square({dof})")
    gate = rp.summary["settings"].get("innovation_gate", 0)
    if gate > 0:
        ax.axhline(gate, color="C3", lw=0.8, ls="--", label=f"gate {gate:g}")
    if seen.any():
        ax.set_yscale("log")
    ax.set(xlabel="t (s)", ylabel="NIS", title="innovations: normalised innovation squared of each fix")
    ax.legend(fontsize=7, loc="upper right")
    fig.savefig(out / "innovations.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    names.append("innovations.png")

    if g.truth is not None:
        d = res.meas[:3] - g.truth[:, :n]
        d[2] = wrap(d[2])
        fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True, layout="constrained")
        for row, lab in ((d[0] * 1e3, "x"), (d[1] * 1e3, "y")):
            plot_signal(axes[0], t, row, label=lab)
        sig = 3e3 * np.sqrt(np.maximum(res.P_diag[0], 0))
        axes[0].plot(t, sig, color="0.5", lw=0.6, label="EKF 3 sigma (x)")
        axes[0].plot(t, -sig, color="0.5", lw=0.6)
        axes[0].set(ylabel="position error (mm)")
        plot_signal(axes[1], t, d[2] * 1e3, label="theta")
        axes[1].set(ylabel="heading error (mrad)", xlabel="t (s)")
        for ax in axes:
            ax.legend(fontsize=8, loc="upper right")
        axes[0].set_title("estimate minus truth (the present estimate; the EKF's sigma at its own time)")
        fig.savefig(out / "errors.png", dpi=110)
        plt.close(fig)
        names.append("errors.png")
    return names


def write(rp: Replay, out: Path, plots: bool = True) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    (out / "estimate.csv").write_text(estimate_csv(rp))
    (out / "innovations.csv").write_text(innovations_csv(rp))
    summary = dict(rp.summary)
    if plots:
        summary["figures"] = plot(rp, out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    return summary
