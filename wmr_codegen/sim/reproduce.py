"""`wmr-codegen reproduce`: the paper's Section 4, as printed and in a configuration that works."""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wmr_codegen.controller.config import ControllerConfig, as_printed_config_path, data_path, load_config
from wmr_codegen.controller.core import build_controller
from wmr_codegen.model import Model
from wmr_codegen.sim.envelope import plot_signal
from wmr_codegen.sim.kinematic_floor import perfect_velocity_tracking
from wmr_codegen.sim.results import target_path, write_run
from wmr_codegen.sim.runner import SimResult, simulate_sampled
from wmr_codegen.sim.scenario import Scenario, load_scenario

TUNED_TAU_MAX = 30.0  # N m, the actuator limit the working configuration must live with
# timeseries.csv of each run keeps every 10th sample (4000 rows): summary.json and the figures use every sample.
CSV_EVERY = 10

# Numbers the paper reports in Section 4: (example, controller) -> {figure: value}.
PAPER = {
    ("example1", "proposed"): {"steady_state_max_abs_e": [0.025, 0.013], "peak_tau": [24.0, 26.0]},
    ("example1", "world"): {"steady_state_max_abs_e": [0.041, 0.07], "peak_tau": [152.0, -41.0]},
    ("example2", "proposed"): {"peak_tau": [14.2, 13.9]},
    ("example2", "linear"): {"peak_tau": [81.0, 74.0]},
}
COMPARISON = {"example1": "world", "example2": "linear"}
LABEL = {"proposed": "proposed (19)", "linear": "linear [11]", "world": "world frame [32]-style"}


@dataclass
class Run:
    example: str
    controller: str
    variant: str
    scenario: Scenario
    config: ControllerConfig
    result: SimResult | None = None
    summary: dict | None = None

    @property
    def dir(self) -> str:
        return f"{self.example}-{self.controller}-{self.variant}"


def plan() -> list[Run]:
    printed = load_config(as_printed_config_path())
    tuned = load_config(data_path("controller_tuned.toml"))
    runs = []
    for ex in ("example1", "example2"):
        sc = load_scenario(ex)
        for law in ("proposed", COMPARISON[ex]):
            runs.append(Run(ex, law, "as-printed", sc, printed.replace(law=law)))
        if ex == "example2":  # Fig. 14: without the boundary layers (36)-(37)
            runs.append(Run(ex, "proposed", "no-boundary-layers", sc, printed.replace(psi=0.0, kappa=0.0)))
        sc_lim = sc.replace(tau_max=TUNED_TAU_MAX)
        for law in ("proposed", COMPARISON[ex]):
            runs.append(Run(ex, law, "tuned", sc_lim, tuned.replace(law=law)))
    return runs


def _fmt(v) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"
    return f"{v:.3g}"


def _figure(out: Path, name: str, runs: list[Run], kind: str, title: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if kind == "trajectory":
        fig, ax = plt.subplots(figsize=(6, 5))
        r0 = runs[0]
        t = r0.result.t[:: max(1, r0.result.t.size // 2000)]
        D = target_path(r0.scenario, t)
        ax.plot(D[0], D[1], "k--", label="target D")
        for r in runs:
            res = r.result
            c = r.result.meta.get("c", 0.5)
            P = res.x[0:2] + c * np.vstack([np.cos(res.x[2]), np.sin(res.x[2])])
            ax.plot(P[0], P[1], label=f"P, {LABEL[r.controller]}", lw=1)
        ax.set(xlabel="x (m)", ylabel="y (m)", title=title)
        ax.axis("equal")
        ax.legend(fontsize=8)
    else:
        rows = {"errors": (slice(0, 2), "e", "diag"), "velocity": (slice(2, 4), "s", "diag"), "torques": (slice(0, 2), "tau", "tau_applied")}[kind]
        fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
        for r in runs:
            res = r.result
            data = getattr(res, rows[2])[rows[0]]
            lab = LABEL[r.controller] + ("" if r.variant in ("as-printed", "tuned") else f" ({r.variant})")
            for i, ax in enumerate(axes):
                plot_signal(ax, res.t, data[i], label=lab)
        for i, ax in enumerate(axes):
            sub = ["_1", "_2"] if rows[1] != "tau" else ["_R", "_L"]
            ax.set_ylabel(f"{rows[1]}{sub[i]}")
            ax.axvline(runs[0].scenario.steady_state_from, color="grey", lw=0.5, ls=":")
        axes[0].set_title(title)
        axes[0].legend(fontsize=8)
        axes[1].set_xlabel("t (s)")
    fig.savefig(out / name, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return name


def reproduce(out: Path, say=lambda msg: print(msg, file=sys.stderr)) -> dict:
    """Run every case into `out` (which must be a fresh or temporary directory)."""
    model = Model.load()
    runs = plan()
    t_start = time.perf_counter()
    for i, r in enumerate(runs, 1):
        t0 = time.perf_counter()
        r.result = simulate_sampled(model, build_controller(model, r.config), r.scenario)
        r.result.meta["c"] = model.params["c"]
        r.summary = write_run(r.result, r.scenario, out / r.dir, f"{r.example}, {LABEL[r.controller]}, {r.variant}", every=CSV_EVERY)
        say(f"[{i}/{len(runs)}] {r.dir:<40s} {time.perf_counter() - t0:5.1f} s  {r.result.status}")
    say("kinematic slip floor (v = v_d)")
    floors = {}
    for ex in ("example1", "example2"):
        for variant, cfg in (("as-printed", load_config(as_printed_config_path())), ("tuned", load_config(data_path("controller_tuned.toml")))):
            floors[(ex, variant)] = perfect_velocity_tracking(model, cfg, load_scenario(ex))["steady_state_max_abs_e"]
    (out / "runs.json").write_text(json.dumps([{"example": r.example, "controller": r.controller, "variant": r.variant, "dir": r.dir} for r in runs], indent=2) + "\n")
    say("figures and report")
    figures = {}
    for ex in ("example1", "example2"):
        for variant in ("as-printed", "tuned"):
            group = [r for r in runs if r.example == ex and r.variant == variant]
            tag = f"{ex}-{variant}"
            figures[tag] = [
                _figure(out, f"{tag}-trajectory.png", group, "trajectory", f"{ex}, {variant}: trajectories"),
                _figure(out, f"{tag}-errors.png", group, "errors", f"{ex}, {variant}: position errors e"),
                _figure(out, f"{tag}-velocity.png", group, "velocity", f"{ex}, {variant}: velocity errors s"),
                _figure(out, f"{tag}-torques.png", group, "torques", f"{ex}, {variant}: torques"),
            ]
    fig14 = [r for r in runs if r.example == "example2" and r.controller == "proposed" and r.variant in ("as-printed", "no-boundary-layers")]
    figures["fig14"] = [_figure(out, "fig14-boundary-layers.png", fig14, "torques", "example2: torques with and without the boundary layers (36)-(37)")]
    (out / "report.md").write_text(report_markdown(runs, floors, figures, time.perf_counter() - t_start))
    return {"runs": len(runs), "wall_s": time.perf_counter() - t_start}


def report_markdown(runs: list[Run], floors: dict, figures: dict, wall: float) -> str:
    by = {(r.example, r.controller, r.variant): r.summary for r in runs}
    L = ["# Reproduction of Section 4", ""]
    L += [
        "Each run is sampled at 1 kHz (zero-order hold, RK4 plant) for 40 s; the steady-state window",
        "is t >= 20 s (the paper states neither: docs/DECISIONS.md). *As printed* is the paper's",
        "configuration with the proof's signs and no guard on the zeta_1 = 0 singularity, and no",
        f"actuator limit in the plant. *Tuned* is `controller_tuned.toml` with a {TUNED_TAU_MAX:g} N m limit",
        "in the plant. Peak torques are of the torque the plant receives.",
        "",
        "## Paper vs measured",
        "",
        "| example | controller | figure | paper | as printed | tuned |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for (ex, law), figs in PAPER.items():
        for key, val in figs.items():
            a, t = by.get((ex, law, "as-printed")), by.get((ex, law, "tuned"))
            L.append(f"| {ex} | {LABEL[law]} | {key} | {_fmt(val)} | {_fmt(a and a[key])} | {_fmt(t and t[key])} |")
    L += ["", "## Why the printed configuration does not reproduce the printed numbers", ""]
    a1 = by[("example1", "proposed", "as-printed")]
    L += [
        f"- zeta_1 reaches {a1['zeta1_min']:.3g} in Example 1 (crossed zero: {a1['zeta1_crossed_zero']}): h is singular there",
        "  (Remark 2), and the exact inverse of (14) asks for huge wheel speeds;",
        f"  the largest |v_d| was {a1['v_d_max_abs']:.3g} rad/s, and the peak torque {a1['max_abs_tau']:.3g} N m.",
        "- Even with perfect velocity tracking (v = v_d, no dynamics at all), the printed kinematic gains leave",
        "  this steady-state max|e| under the slips (31), the slip floor of the kinematic loop alone:",
        "",
        "| example | as printed | tuned |",
        "| --- | --- | --- |",
    ]
    for ex in ("example1", "example2"):
        L.append(f"| {ex} | {_fmt(floors[(ex, 'as-printed')])} | {_fmt(floors[(ex, 'tuned')])} |")
    L += [
        "",
        "  The paper's Example 1 error [0.025, 0.013] m is below that floor, so no dynamic loop could reach it",
        "  with the printed Lambda, psi and Gamma_hat(0).",
        "",
        "## The tuned configuration and what it changes",
        "",
        "Printed gains, plus: the damped least-squares guard (mu = 0.02) on h^{-1}; v_d bounded to 15 rad/s per",
        "wheel; the kinematic boundary layer psi narrowed from 0.05 to 0.01 m and Gamma_hat(0) raised from 0.5",
        "to 1.0 m/s, which raises the robust gain inside the layer from 10 to 100 1/s. Nothing was tuned to",
        "hit a number without saying so; the tuned numbers sit beside the printed ones above.",
        "",
        "Noticed and not yet explained: with the bound on v_d, the perfect-tracking floor of the tuned",
        "configuration (table above) is higher than what its closed loop achieves. Perfect tracking caps the",
        "wheel speeds at v_max, while the real wheel speeds v are not capped (s may be non-zero), so it is",
        "not a lower bound once v_d is saturated.",
        "",
        "## All runs",
        "",
        "| run | status | ss max abs e (m) | rms e (m) | peak tau (N m) | saturated | zeta_1 min | final Gamma_hat, gamma_hat, W_F |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in runs:
        s = r.summary
        sat = "n/a" if s["saturated_fraction"] is None else f"{100 * s['saturated_fraction']:.1f} %"
        L.append(
            f"| [{r.dir}]({r.dir}/summary.json) | {s['status']} | {_fmt(s['steady_state_max_abs_e'])} | {_fmt(s['rms_e'])} | "
            f"{_fmt(s['peak_tau'])} | {sat} | {s['zeta1_min']:.3g} | {_fmt([s['final_Gamma_hat'], s['final_gamma_hat'], s['final_W_hat_fro']])} |"
        )
    L += ["", "## Figures", ""]
    paper_fig = {"example1": "Figs 7-9", "example2": "Figs 10-13"}
    for tag, names in figures.items():
        ex = tag.split("-")[0]
        L.append(f"### {tag} ({paper_fig.get(ex, 'Fig. 14')})" if tag != "fig14" else "### Fig. 14: the boundary layers")
        L.append("")
        L += [f"![{n}]({n})" for n in names]
        L.append("")
    L.append(f"Written by `wmr-codegen reproduce` in {wall:.1f} s.")
    return "\n".join(L) + "\n"
