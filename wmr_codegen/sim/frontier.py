"""The noise and design frontiers: what the loop gives as the sensors worsen, and over the design's knobs.

Two sweeps of whole closed loops (compiled, every sample, the plant's true error), each point
judged against the lab and field rows (docs/DECISIONS.md, "Sensors in the loop"):

- the noise frontier: the lab suite with its fix position deviation from 1 um to 2 cm (heading
  deviation, encoders, gyro and latency as in the suite), the default controller and the linear
  law [11] with the same gains; Example 1, 30 N m, 1 kHz;
- the design frontier: the default controller with the two knobs that set its high-frequency
  gain (docs/DECISIONS.md, "Gains for real sensors") moved off the default: sample_gain (the
  layers' chord-gain cap, "Boundary layers sized to the sample rate") and the torque filter's bandwidth, on exact states and on lab sensors.

The figures: noise_frontier.png (steady-state max|e| and tau variation against the deviation)
and design_frontier.png (tau variation against the lateral error, one point per design, the
lab bounds drawn). frontier.json holds every point.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np

LAB_BOUNDS = {"max_abs_e": (0.025, 0.013), "peak_tau": 5.0, "tau_variation": 0.05}
IDEAL_BOUNDS = {"max_abs_e": (0.025, 0.013), "peak_tau": 2.0, "tau_variation": 0.05}
POSITION_SIGMAS = (1e-6, 1e-5, 3e-5, 1e-4, 2e-4, 5e-4, 1e-3, 3e-3, 1e-2, 2e-2)
SAMPLE_GAINS = (0.012, 0.018, 0.026, 0.05)
TORQUE_FILTERS = (0.0, 100.0, 150.0, 250.0)
LAWS = (("proposed", "proposed (default)"), ("linear", "linear [11], same gains"))


def _figures(summary: dict) -> dict:
    return {
        "max_abs_e": summary["steady_state_max_abs_e"],
        "peak_tau": max(summary["steady_state_peak_abs_tau"]),
        "tau_variation": max(summary["tau_variation"]),
        "saturated": summary["steady_state_saturated_fraction"],
        "estimator_rms_position_error": summary.get("estimator_rms_position_error"),
    }


def meets(fig: dict, bounds: dict) -> bool:
    """Whether one point meets the bounds: each error component, the peak, the variation, no saturation."""
    e = fig["max_abs_e"]
    return (e[0] is not None and e[0] <= bounds["max_abs_e"][0] and e[1] <= bounds["max_abs_e"][1]
            and fig["peak_tau"] <= bounds["peak_tau"] and fig["tau_variation"] <= bounds["tau_variation"]
            and not fig["saturated"])


def noise_frontier(say: Callable[[str], None], scenario: str = "example1", seed: int = 1) -> list[dict]:
    """One row per (law, fix position deviation) on the lab suite."""
    from wmr_codegen.sim.api import simulate
    from wmr_codegen.sensors.suite import load_suite

    lab = load_suite("lab")
    rows = []
    for law, label in LAWS:
        for sigma in POSITION_SIGMAS:
            suite = dataclasses.replace(lab, name=f"lab, fixes {sigma:g} m", fix_position_sigma=sigma)
            s = simulate(scenario, controller=law, sensors=suite, tau_max=30.0, seed=seed).summary
            rows.append({"law": label, "position_sigma": sigma, **_figures(s), "meets_lab_row": meets(_figures(s), LAB_BOUNDS)})
            say(f"frontier: {label}, fix sigma {sigma:g} m")
    return rows


def design_frontier(say: Callable[[str], None], scenario: str = "example1", seed: int = 1) -> list[dict]:
    """One row per (sample_gain, torque_filter): the default otherwise (no layer_gain_max), ideal and lab."""
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.sim.api import simulate

    base = load_config(None)
    rows = []
    for rho in SAMPLE_GAINS:
        for w in TORQUE_FILTERS:
            # layer_gain_max lifted, so that sample_gain alone sets the cap (at 1 kHz the default's
            # min(rho M1/dt, 7) is the same 6.93 N m s/rad as rho = 0.018 without it).
            cfg = base.replace(sample_gain=rho, layer_gain_max=0.0, torque_filter=w)
            row = {"sample_gain": rho, "torque_filter": w}
            for suite, bounds in (("ideal", IDEAL_BOUNDS), ("lab", LAB_BOUNDS)):
                fig = _figures(simulate(scenario, config=cfg, sensors=suite, tau_max=30.0, seed=seed).summary)
                row[suite] = {**fig, "meets": meets(fig, bounds)}
            rows.append(row)
            say(f"frontier: sample_gain {rho:g}, torque filter {w:g} rad/s")
    return rows


def plot_noise(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_e, ax_v) = plt.subplots(1, 2, figsize=(11, 4.2))
    for label in dict.fromkeys(r["law"] for r in rows):
        pts = [r for r in rows if r["law"] == label]
        sig = [r["position_sigma"] for r in pts]
        e2 = [np.nan if r["max_abs_e"][1] is None else r["max_abs_e"][1] for r in pts]
        ax_e.loglog(sig, e2, "o-", label=label)
        ax_v.loglog(sig, [r["tau_variation"] for r in pts], "o-", label=label)
    ax_e.axhline(LAB_BOUNDS["max_abs_e"][1], color="k", ls="--", lw=1, label="bound on e_2 (13 mm)")
    ax_v.axhline(LAB_BOUNDS["tau_variation"], color="k", ls="--", lw=1, label="bound (0.05 N m/sample)")
    ax_e.axvline(2e-4, color="grey", lw=0.8)
    ax_v.axvline(2e-4, color="grey", lw=0.8)
    ax_e.set(xlabel="fix position sigma (m); grey: the lab suite", ylabel="steady-state max |e_2| (m)", title="Tracking, true error")
    ax_v.set(xlabel="fix position sigma (m); grey: the lab suite", ylabel="tau variation (N m / sample)", title="What the motor sees")
    for ax in (ax_e, ax_v):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Noise frontier: Example 1, lab sensors but the fixes' position noise, EKF, 30 N m, 1 kHz")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_design(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    for r in rows:
        lab, ideal = r["lab"], r["ideal"]
        e2 = lab["max_abs_e"][1] if lab["max_abs_e"][1] is not None else np.nan
        marker = "o" if ideal["meets"] else "x"
        color = "tab:green" if lab["meets"] and ideal["meets"] else ("tab:orange" if ideal["meets"] else "tab:red")
        ax.scatter(e2, lab["tau_variation"], marker=marker, color=color, s=40)
        ax.annotate(f"{r['sample_gain']:g}/{r['torque_filter']:g}", (e2, lab["tau_variation"]), fontsize=7,
                    xytext=(3, 3), textcoords="offset points")
    ax.axvline(LAB_BOUNDS["max_abs_e"][1], color="k", ls="--", lw=1)
    ax.axhline(LAB_BOUNDS["tau_variation"], color="k", ls="--", lw=1)
    ax.set(xscale="log", yscale="log", xlabel="lab: steady-state max |e_2| (m)", ylabel="lab: tau variation (N m / sample)",
           title="Design frontier: sample_gain / torque filter (rad/s)\ngreen: every bound, ideal and lab; "
                 "orange: ideal only; x: ideal fails")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write(out: Path, say: Callable[[str], None]) -> dict:
    """Both frontiers into `out`: frontier.json and the two figures."""
    import json

    noise = noise_frontier(say)
    design = design_frontier(say)
    plot_noise(noise, out / "noise_frontier.png")
    plot_design(design, out / "design_frontier.png")
    result = {"noise": noise, "design": design, "lab_bounds": LAB_BOUNDS, "ideal_bounds": IDEAL_BOUNDS}
    (out / "frontier.json").write_text(json.dumps(result, indent=1) + "\n")
    return result
