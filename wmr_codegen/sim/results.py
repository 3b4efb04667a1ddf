"""What a run writes: summary.json, timeseries.csv and figures."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from wmr_codegen.controller.core import DIAG_NAMES
from wmr_codegen.sim.envelope import plot_signal
from wmr_codegen.sim.metrics import torque_metrics
from wmr_codegen.sim.series import SimResult
from wmr_codegen.sim.scenario import Scenario
from wmr_codegen.sim.verdict import Criteria, capped_fraction, judge


def summarize(res: SimResult, scenario: Scenario, criteria: Criteria) -> dict:
    """The figures of a run and its verdict against `criteria` (sim.verdict: status, message and
    the bounds judged against); the steady-state window is t >= scenario.steady_state_from."""
    e, ss = res.diag[0:2], res.t >= scenario.steady_state_from
    zeta1 = res.diag[8]
    peak_idx = np.argmax(np.abs(res.tau_applied), axis=1) if res.t.size else [0, 0]
    sat = None
    if scenario.tau_max > 0 and res.t.size:
        sat = float(np.mean(np.any(np.abs(res.tau) > scenario.tau_max, axis=0)))
    wall = res.wall_s
    reached = res.t_reached
    figures = {
        "message": res.message,
        "finished": res.status == "finished",
        "nonfinite": res.nonfinite,
        "mode": res.mode,
        "t_reached": reached,
        "duration": scenario.duration,
        "steady_state_from": scenario.steady_state_from,
        "steady_state_max_abs_e": np.abs(e[:, ss]).max(axis=1).tolist() if ss.any() else None,
        "rms_e": np.sqrt(np.mean(e[:, ss] ** 2, axis=1)).tolist() if ss.any() else None,
        "peak_tau": [float(res.tau_applied[i, peak_idx[i]]) for i in range(2)] if res.t.size else None,
        "max_abs_tau": float(np.abs(res.tau_applied).max()) if res.t.size else None,
        "peak_tau_commanded": float(np.abs(res.tau).max()) if res.t.size else None,
        "saturated_fraction": sat,
        "zeta1_min": float(zeta1.min()) if res.t.size else None,
        "zeta1_crossed_zero": bool(np.any(zeta1 <= 0)) if res.t.size else None,
        "v_d_max_abs": float(np.abs(res.diag[4:6]).max()) if res.t.size else None,
        "steady_state_vd_capped_fraction": capped_fraction(res.diag[4:6], ss, criteria.limits.wheel_speed),
        "final_Gamma_hat": float(res.gains[0, -1]) if res.t.size else None,
        "final_gamma_hat": float(res.gains[1, -1]) if res.t.size else None,
        "final_W_hat_fro": float(res.gains[2, -1]) if res.t.size else None,
        "controller_impl": res.meta.get("controller_impl", "casadi"),
        **torque_metrics(res.t, res.tau, res.tau_applied, res.gains[1], res.gains[0], scenario.tau_max, scenario.steady_state_from),
        "wall_s": wall,
        "realtime_factor": reached / wall if wall > 0 else None,
        **estimator_errors(res, ss),
        **{k: v for k, v in res.meta.items() if isinstance(v, (int, float, str))},
    }
    return {"status": None, **figures, **judge(figures, criteria)}


def estimate_minus_truth(meas: np.ndarray, x: np.ndarray) -> np.ndarray:
    """meas - x, the heading difference wrapped to [-pi, pi) as the loop's accumulator wraps it."""
    d = meas - x
    d[2] = (d[2] + np.pi) % (2 * np.pi) - np.pi
    return d


def estimator_errors(res: SimResult, ss: np.ndarray) -> dict:
    """Steady-state RMS of what the controller saw against the truth: the position (m, the
    distance in the plane) and the heading (rad, wrapped). None without a record of it."""
    if res.meas is None or not ss.any():
        return {"estimator_rms_position_error": None, "estimator_rms_heading_error": None}
    d = estimate_minus_truth(res.meas[:, ss], res.x[:, ss])
    heading = d[2]
    with np.errstate(over="ignore"):  # a diverged estimate's square is inf, as the loop's accumulator has it
        return {"estimator_rms_position_error": float(np.sqrt(np.mean(d[0] ** 2 + d[1] ** 2))),
                "estimator_rms_heading_error": float(np.sqrt(np.mean(heading**2)))}


def timeseries_csv(res: SimResult, every: int = 1) -> str:
    """One row per sample (or per `every` samples): time, state, torques, diagnostics, gains.

    Every value as "%.9g": one C-level format per row over a list (40 000 rows in a
    fraction of a second; the csv module with a format call per value took 1.6 s).
    """
    head = ["t", "x_M", "y_M", "theta", "phidot_R", "phidot_L", "tau_R", "tau_L", "tau_applied_R", "tau_applied_L",
            *DIAG_NAMES, "Gamma_hat", "gamma_hat", "W_hat_fro"]
    rows = [res.t, res.x, res.tau, res.tau_applied, res.diag, res.gains]
    formats = ["%.9g"] * len(head)
    if res.meas is not None and res.meta.get("sensors", "ideal") != "ideal":
        # What the controller saw (the estimator's output on raw sensors), exact: `replay` of the
        # run's sensor_log.csv gives these numbers back (docs/DECISIONS.md, "Replay").
        head += ["meas_x_M", "meas_y_M", "meas_theta", "meas_phidot_R", "meas_phidot_L"]
        rows.append(res.meas)
        formats += ["%.17g"] * 5
    data = np.vstack(rows)[:, ::every]
    row = ",".join(formats) + "\n"
    return ",".join(head) + "\n" + "".join([row % tuple(r) for r in data.T.tolist()])


def target_path(scenario: Scenario, t: np.ndarray) -> np.ndarray:
    return scenario.target_values(np.asarray(t, dtype=float), 0)


def plot_run(res: SimResult, scenario: Scenario, out_dir: Path, title: str) -> list[str]:
    """trajectory.png, errors.png, torques.png, velocity_errors.png; returns the names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    t = res.t
    c = res.meta.get("c", 0.5)
    th = res.x[2]
    P = res.x[0:2] + c * np.vstack([np.cos(th), np.sin(th)])
    D = target_path(scenario, t[:: max(1, t.size // 2000)])

    fig, ax = plt.subplots(figsize=(6, 5), layout="constrained")
    ax.plot(D[0], D[1], "k--", label="target D")
    ax.plot(P[0], P[1], label="point P", lw=0.9)
    ax.set(xlabel="x (m)", ylabel="y (m)", title=f"{title}: trajectory", aspect="equal")
    ax.legend()
    fig.savefig(out_dir / "trajectory.png", dpi=110)
    plt.close(fig)
    names.append("trajectory.png")

    for fname, rows, labels, ylabel in (
        ("errors.png", res.diag[0:2], ["e1", "e2"], "position error e (m)"),
        ("torques.png", res.tau_applied, ["tau_R", "tau_L"], "applied torque (N m)"),
        ("velocity_errors.png", res.diag[2:4], ["s_R", "s_L"], "velocity error s (rad/s)"),
    ):
        fig, ax = plt.subplots(figsize=(7, 3.2), layout="constrained")
        for row, lab in zip(rows, labels):
            plot_signal(ax, t, row, label=lab)
        ax.set(xlabel="t (s)", ylabel=ylabel, title=f"{title}: {ylabel} (min/max per column)")
        ax.axvline(scenario.steady_state_from, color="grey", lw=0.5, ls=":")
        ax.legend()
        fig.savefig(out_dir / fname, dpi=110)
        plt.close(fig)
        names.append(fname)
    if res.meas is not None and res.meta.get("sensors", "ideal") != "ideal":
        names.append(plot_estimate(res, scenario, out_dir, title))
    return names


def plot_estimate(res: SimResult, scenario: Scenario, out_dir: Path, title: str) -> str:
    """estimate.png: what the controller saw against the plant's truth, every sample (min/max per column)."""
    import matplotlib.pyplot as plt

    d = estimate_minus_truth(res.meas, res.x)
    fig, axes = plt.subplots(3, 1, figsize=(7, 6.4), sharex=True, layout="constrained")
    rows = ((d[0:2] * 1e3, ["x", "y"], "position error (mm)"), (d[2:3] * 1e3, ["theta"], "heading error (mrad)"),
            (d[3:5], ["phi'_R", "phi'_L"], "wheel speed error (rad/s)"))
    for ax, (sig, labels, ylabel) in zip(axes, rows):
        for row, lab in zip(sig, labels):
            plot_signal(ax, res.t, row, label=lab)
        ax.axvline(scenario.steady_state_from, color="grey", lw=0.5, ls=":")
        ax.set(ylabel=ylabel)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1].set(xlabel="t (s)")
    sensors, est = res.meta.get("sensors"), res.meta.get("estimator")
    axes[0].set_title(f"{title}\nestimate minus truth: {sensors} sensors, {est} estimator")
    fig.savefig(out_dir / "estimate.png", dpi=110)
    plt.close(fig)
    return "estimate.png"


def write_run(res: SimResult, scenario: Scenario, out_dir: Path, title: str, criteria: Criteria, plots: bool = True,
              every: int = 1) -> dict:
    """Write summary.json (the figures and the verdict against `criteria`), timeseries.csv (every
    `every`-th sample; 1 = all), on raw sensors sensor_log.csv (every sample: the log format of
    wmr_codegen.replay.log) and the figures into out_dir."""
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = summarize(res, scenario, criteria)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out_dir / "timeseries.csv").write_text(timeseries_csv(res, every=every))
    if res.frames is not None and "fix_latency_samples" in res.meta:
        from wmr_codegen.replay.log import csv_text, from_frames

        # The raw frames the firmware saw, with the truth and the commands: a log `replay` reads.
        log = from_frames(res.t, res.frames, int(res.meta["fix_latency_samples"]), bool(res.meta["fix_heading"]), res.x[:3], res.tau)
        (out_dir / "sensor_log.csv").write_text(csv_text(log))
    if plots:
        summary["figures"] = plot_run(res, scenario, out_dir, title)
    return summary
