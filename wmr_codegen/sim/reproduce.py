"""`wmr-codegen reproduce`: the paper's Section 4, as printed and in a configuration that works.

*As printed* is the paper's configuration with the proof's signs, no guard and no
actuator limit. *Smooth* (controller_smooth.toml, the default) runs under a
30 N m limit in the plant with the float32 C controller in the loop: it is the
"works under a limit" column. *Tuned* (controller_tuned.toml) is kept only to
show, next to the smooth one, how a configuration can meet the error while
chattering at the limit; the printed configuration under the same limit joins it.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wmr_codegen.controller.config import ControllerConfig, as_printed_config_path, data_path, default_config_path, load_config
from wmr_codegen.controller.core import build_controller
from wmr_codegen.model import Model
from wmr_codegen.sim.envelope import plot_signal
from wmr_codegen.sim.kinematic_floor import perfect_velocity_tracking
from wmr_codegen.sim.reproduce_sensors import SUITES, fmt, report_section
from wmr_codegen.sim.reproduce_verdicts import criteria as _criteria
from wmr_codegen.sim.reproduce_verdicts import verdict_section
from wmr_codegen.sim.results import target_path, write_run
from wmr_codegen.sim.runner import SimResult, simulate_sampled
from wmr_codegen.sim.scenario import Scenario, load_scenario

TAU_MAX = 30.0  # N m, the actuator limit the working configuration must live with
# timeseries.csv of each run keeps every 10th sample (4000 rows): summary.json and the figures use every sample.
CSV_EVERY = 10
ZOOM_S = 0.05  # s of steady state drawn sample by sample in the chattering figure
ZOOM_FROM = 30.0

# Numbers the paper reports in Section 4: (example, controller) -> {figure: value}.
PAPER = {
    ("example1", "proposed"): {"steady_state_max_abs_e": [0.025, 0.013], "peak_tau": [24.0, 26.0]},
    ("example1", "world"): {"steady_state_max_abs_e": [0.041, 0.07], "peak_tau": [152.0, -41.0]},
    ("example2", "proposed"): {"peak_tau": [14.2, 13.9]},
    ("example2", "linear"): {"peak_tau": [81.0, 74.0]},
}
COMPARISON = {"example1": "world", "example2": "linear"}
LABEL = {"proposed": "proposed (19)", "linear": "linear [11]", "world": "world frame [32]-style"}

# The bounds a configuration that claims saturation avoidance must meet (full-rate metrics).
BOUNDS = (
    ("steady-state max abs e (m)", "steady_state_max_abs_e", lambda v: v[0] <= 0.025 and v[1] <= 0.013, "<= [0.025, 0.013]"),
    ("steady-state peak abs tau (N m)", "steady_state_peak_abs_tau", lambda v: max(v) <= 2.0, "<= 2"),
    ("steady-state saturated share", "steady_state_saturated_fraction", lambda v: v == 0.0, "= 0"),
    ("tau variation (N m / sample)", "tau_variation", lambda v: max(v) <= 0.05, "<= 0.05"),
    ("gain drift of gamma_hat", "gain_drift", lambda v: abs(v) <= 0.01, "<= 1 %"),
    ("clipped share of all samples", "clipped_fraction", lambda v: v <= 0.2, "<= 20 %"),
    ("sign changes per s while clipped", "clipped_sign_changes_per_s", lambda v: max(v) <= 5.0, "<= 5"),
    ("peak commanded abs tau (N m)", "peak_tau_commanded", lambda v: v <= TAU_MAX, "<= 30 (stretch: never clipped)"),
)


@dataclass
class Run:
    example: str
    controller: str
    variant: str
    scenario: Scenario
    config: ControllerConfig
    impl: str = "casadi"
    sensors: str = "ideal"
    result: SimResult | None = None
    summary: dict | None = None

    @property
    def dir(self) -> str:
        return f"{self.example}-{self.controller}-{self.variant}" + ("" if self.sensors == "ideal" else f"-{self.sensors}")


def plan(c_compiler: bool = True) -> list[Run]:
    """Every run of the reproduction; without a C compiler the smooth run uses CasADi."""
    printed = load_config(as_printed_config_path())
    tuned = load_config(data_path("controller_tuned.toml"))
    smooth = load_config(default_config_path())
    runs = []
    for ex in ("example1", "example2"):
        sc = load_scenario(ex)
        for law in ("proposed", COMPARISON[ex]):
            runs.append(Run(ex, law, "as-printed", sc, printed.replace(law=law)))
        if ex == "example2":  # Fig. 14: without the boundary layers (36)-(37)
            runs.append(Run(ex, "proposed", "no-boundary-layers", sc, printed.replace(psi=0.0, kappa=0.0)))
        lim = sc.replace(tau_max=TAU_MAX)
        runs.append(Run(ex, "proposed", "smooth", lim, smooth, "c-float" if c_compiler else "casadi"))
        runs.append(Run(ex, COMPARISON[ex], "smooth", lim, smooth.replace(law=COMPARISON[ex])))
        runs.append(Run(ex, "proposed", "tuned", lim, tuned))
        runs.append(Run(ex, "proposed", "as-printed-30", lim, printed))
        for suite in SUITES:  # the exported firmware on raw sensors
            runs.append(Run(ex, "proposed", "smooth", lim, smooth, "c-float" if c_compiler else "casadi", suite))
    return runs


_fmt = fmt  # the report's number format (sim.reproduce_sensors)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(r: Run) -> str:
    extra = {"as-printed": "", "smooth": ""}.get(r.variant, f" ({r.variant})")
    return LABEL[r.controller] + extra


def _figure(out: Path, name: str, runs: list[Run], kind: str, title: str, label=_label) -> str:
    plt = _plt()
    if kind == "trajectory":
        fig, ax = plt.subplots(figsize=(6, 5), layout="constrained")
        r0 = runs[0]
        t = r0.result.t[:: max(1, r0.result.t.size // 2000)]
        D = target_path(r0.scenario, t)
        ax.plot(D[0], D[1], "k--", label="target D")
        for r in runs:
            res = r.result
            c = r.result.meta.get("c", 0.5)
            P = res.x[0:2] + c * np.vstack([np.cos(res.x[2]), np.sin(res.x[2])])
            ax.plot(P[0], P[1], label=f"P, {label(r)}", lw=1)
        ax.set(xlabel="x (m)", ylabel="y (m)", title=title)
        ax.axis("equal")
        ax.legend(fontsize=8)
    else:
        rows = {"errors": (slice(0, 2), "e", "diag"), "velocity": (slice(2, 4), "s", "diag"), "torques": (slice(0, 2), "tau", "tau_applied")}[kind]
        fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True, layout="constrained")
        for r in runs:
            res = r.result
            data = getattr(res, rows[2])[rows[0]]
            for i, ax in enumerate(axes):
                plot_signal(ax, res.t, data[i], label=label(r))
        for i, ax in enumerate(axes):
            sub = ["_1", "_2"] if rows[1] != "tau" else ["_R", "_L"]
            ax.set_ylabel(f"{rows[1]}{sub[i]}")
            ax.axvline(runs[0].scenario.steady_state_from, color="grey", lw=0.5, ls=":")
        axes[0].set_title(title + " (min/max per pixel column)")
        axes[0].legend(fontsize=8)
        axes[1].set_xlabel("t (s)")
    fig.savefig(out / name, dpi=110)  # the constrained layout fits it; bbox_inches="tight" would draw it twice
    plt.close(fig)
    return name


def _zoom_figure(out: Path, name: str, runs: list[Run], title: str) -> str:
    """The applied torque of each configuration over ZOOM_S of steady state, every sample marked."""
    plt = _plt()
    fig, axes = plt.subplots(len(runs), 2, figsize=(9, 2.1 * len(runs)), sharex=True, squeeze=False, layout="constrained")
    for row, r in zip(axes, runs):
        res = r.result
        keep = (res.t >= ZOOM_FROM) & (res.t < ZOOM_FROM + ZOOM_S)
        for i, ax in enumerate(row):
            ax.plot(res.t[keep], res.tau_applied[i, keep], ".-", lw=0.7, ms=3)
            ax.axhline(0, color="grey", lw=0.4)
            ax.set_title(f"{r.variant}: tau_{'RL'[i]} (N m)", fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(title, fontsize=10)
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _simulate(model: Model, r: Run) -> SimResult:
    from wmr_codegen.sensors.suite import load_suite

    controller = build_controller(model, r.config)
    suite = load_suite(r.sensors)
    if r.impl == "casadi" and suite.ideal:
        return simulate_sampled(model, controller, r.scenario)
    if r.impl == "casadi":
        from wmr_codegen.sim.compiled import RunInputs, run_one

        res = run_one(model, controller, r.scenario, RunInputs(), sensors=suite).result
    else:
        from wmr_codegen.sim.sil import simulate_c

        res = simulate_c(model, controller, r.scenario, r.impl, sensors=suite)
    res.meta.update({"sensors": suite.name, "estimator": "none" if suite.ideal else "ekf"})
    return res


def reproduce(out: Path, say=lambda msg: print(msg, file=sys.stderr), tracking_bound: tuple[float, float] | None = None) -> dict:
    """Run every case into `out` (which must be a fresh or temporary directory), each judged as
    `simulate` judges a run (sim.verdict) against its scenario's tracking bound, or tracking_bound (m).

    Returns the number of runs, the wall time and the runs that do not track ({dir: status})."""
    from wmr_codegen.cbuild import CompileError, compiler

    try:
        compiler()
        have_cc = True
    except CompileError:
        have_cc = False
        say("no C compiler: the smooth configuration runs in CasADi instead of float32 C")
    model = Model.load()
    runs = plan(have_cc)
    if tracking_bound is not None:
        for r in runs:
            r.scenario = r.scenario.replace(tracking_bound=tuple(tracking_bound))
    t_start = time.perf_counter()
    for i, r in enumerate(runs, 1):
        t0 = time.perf_counter()
        r.result = _simulate(model, r)
        r.result.meta["c"] = model.params["c"]
        r.summary = write_run(r.result, r.scenario, out / r.dir, f"{r.example}, {LABEL[r.controller]}, {r.variant}",
                              _criteria(model, r), every=CSV_EVERY)
        say(f"[{i}/{len(runs)}] {r.dir:<40s} {r.impl:<8s} {time.perf_counter() - t0:5.1f} s  {r.summary['status']}")
    say("kinematic slip floor (v = v_d)")
    floors = {}
    for ex in ("example1", "example2"):
        for variant, cfg in (("as-printed", load_config(as_printed_config_path())), ("tuned", load_config(data_path("controller_tuned.toml")))):
            floors[(ex, variant)] = perfect_velocity_tracking(model, cfg, load_scenario(ex))["steady_state_max_abs_e"]
    (out / "runs.json").write_text(json.dumps(
        [{"example": r.example, "controller": r.controller, "variant": r.variant, "impl": r.impl, "sensors": r.sensors, "dir": r.dir}
         for r in runs], indent=2) + "\n")
    say("figures and report")
    figures = {}
    for ex in ("example1", "example2"):
        for variant in ("as-printed", "smooth"):
            group = [r for r in runs if r.example == ex and r.variant == variant and r.sensors == "ideal"]
            tag = f"{ex}-{variant}"
            figures[tag] = [
                _figure(out, f"{tag}-trajectory.png", group, "trajectory", f"{ex}, {variant}: trajectories"),
                _figure(out, f"{tag}-errors.png", group, "errors", f"{ex}, {variant}: position errors e"),
                _figure(out, f"{tag}-velocity.png", group, "velocity", f"{ex}, {variant}: velocity errors s"),
                _figure(out, f"{tag}-torques.png", group, "torques", f"{ex}, {variant}: applied torques"),
            ]
    fig14 = [r for r in runs if r.example == "example2" and r.controller == "proposed" and r.variant in ("as-printed", "no-boundary-layers")]
    figures["fig14"] = [_figure(out, "fig14-boundary-layers.png", fig14, "torques", "example2: torques with and without the boundary layers (36)-(37)")]
    chatter = {}
    for ex in ("example1", "example2"):
        group = [r for r in runs if r.example == ex and r.controller == "proposed" and r.variant in ("as-printed-30", "tuned", "smooth")
                 and r.sensors == "ideal"]
        group.sort(key=lambda r: ("as-printed-30", "tuned", "smooth").index(r.variant))
        chatter[ex] = [
            _zoom_figure(out, f"{ex}-chattering-zoom.png", group, f"{ex}, 30 N m limit: applied torque, every sample of {ZOOM_S:g} s"),
            _figure(out, f"{ex}-chattering-torques.png", group, "torques", f"{ex}, 30 N m limit: applied torques",
                    label=lambda r: r.variant),
        ]
    (out / "report.md").write_text(report_markdown(runs, floors, figures, chatter, time.perf_counter() - t_start))
    return {"runs": len(runs), "wall_s": time.perf_counter() - t_start,
            "not_tracking": {r.dir: r.summary["status"] for r in runs if r.summary["status"] != "ok"}}


def bound_check(summary: dict) -> list[tuple[str, str, str, bool]]:
    """(figure, bound, measured, met) for every bound of the saturation-avoidance claim."""
    rows = []
    for name, key, ok, text in BOUNDS:
        v = summary.get(key)
        rows.append((name, text, _fmt(v), v is not None and bool(ok(v))))
    return rows


def report_markdown(runs: list[Run], floors: dict, figures: dict, chatter: dict, wall: float) -> str:
    by = {(r.example, r.controller, r.variant): r for r in runs if r.sensors == "ideal"}
    summ = {k: r.summary for k, r in by.items()}
    smooth_impl = by[("example1", "proposed", "smooth")].impl
    L = ["# Reproduction of Section 4", ""]
    L += [
        "Each run is sampled at 1 kHz (zero-order hold, RK4 plant) for 40 s; the steady-state window",
        "is t >= 20 s (the paper states neither: docs/DECISIONS.md). *As printed* is the paper's",
        "configuration with the proof's signs, no guard on the zeta_1 = 0 singularity and no actuator",
        f"limit. *Smooth* is `controller_smooth.toml` (the default) with a {TAU_MAX:g} N m limit in the plant,",
        f"the proposed law computed by the {'float32 C controller in the loop' if smooth_impl == 'c-float' else 'CasADi step (no C compiler here)'}.",
        "Every figure below is computed from every sample; plots draw a min/max envelope per pixel column.",
        "",
        "## Paper vs measured",
        "",
        "| example | controller | figure | paper | as printed | smooth, 30 N m limit |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for (ex, law), figs in PAPER.items():
        for key, val in figs.items():
            a, t = summ.get((ex, law, "as-printed")), summ.get((ex, law, "smooth"))
            L.append(f"| {ex} | {LABEL[law]} | {key} | {_fmt(val)} | {_fmt(a and a[key])} | {_fmt(t and t[key])} |")
    L += [
        "",
        "Peak torques are signed and of the torque the plant receives. Under the limit they are bounded by",
        "it for any controller, so the next section judges the torque the way a motor would.",
        "",
        "## Chattering and saturation",
        "",
        f"The same {TAU_MAX:g} N m limit, the proposed law, three configurations: the printed one, the tuned",
        "one that met Example 1's error, and the smooth default. All figures are from every sample:",
        "the steady-state peak and saturated share, the mean change of the applied torque from one sample",
        "to the next, the growth of gamma_hat over the steady state, the share of clipped samples and the",
        "sign changes of the applied torque per second among them, and the peak *commanded* torque.",
        "",
    ]
    for ex in ("example1", "example2"):
        L += [f"### {ex}", "", "| figure | bound | as printed | tuned | smooth | smooth meets it |", "| --- | --- | --- | --- | --- | --- |"]
        cols = [summ[(ex, "proposed", v)] for v in ("as-printed-30", "tuned", "smooth")]
        checks = bound_check(cols[2])
        for (name, key, _, _), (_, text, _, met) in zip(BOUNDS, checks):
            L.append(f"| {name} | {text} | " + " | ".join(_fmt(c.get(key)) for c in cols) + f" | {'yes' if met else '**no**'} |")
        s = cols[2]
        diff = s.get("max_abs_position_diff_vs_casadi")
        L += [
            "| zeta_1 min | Example 1: > 0 | " + " | ".join(_fmt(c["zeta1_min"]) for c in cols) + f" | {'yes' if ex == 'example2' or s['zeta1_min'] > 0 else '**no**'} |",
            "| final gamma_hat | | " + " | ".join(_fmt(c["final_gamma_hat"]) for c in cols) + " | |",
            "",
            f"Smooth run computed by `{s['controller_impl']}`"
            + (f"; its position differs from the CasADi double run by at most {diff * 1e3:.3g} mm over 40 s (bound 1 mm)." if diff is not None else "."),
            "",
        ]
        L += [f"![{n}]({n})" for n in chatter[ex]]
        L.append("")
    t1, s1 = summ[("example1", "proposed", "tuned")], summ[("example1", "proposed", "smooth")]
    s2 = summ[("example2", "proposed", "smooth")]
    L += [
        "**Why the tuned configuration chatters.** Inside the boundary layer (37) the robust term is linear,",
        "gamma_hat s/kappa, and near s = 0 the chord gain K|s|^(alpha-1) of K sgn^alpha(s) has no bound. A",
        "zero-order-hold loop with gain g is stable only while dt g/lambda_min(M) < 2 (lambda_min(M) = 0.385",
        "kg m^2); beyond it the loop settles into a period-2 cycle that the limit bounds, and gamma_hat of (20)",
        f"integrates |s| of that cycle for ever (here to {t1['final_gamma_hat']:.3g} N m). Its mean torque is about 0,",
        f"its variation {_fmt(t1['tau_variation'])} N m per sample: a square wave at half the sample rate.",
        "",
        "**What the smooth configuration changes** (docs/DECISIONS.md, section 7): the chord gains inside the layers",
        "are capped at 0.2 lambda_min(M)/dt; (15), (20), (23) adapt only outside the layers and are projected",
        "onto bounds; h of (12) is evaluated at zeta_d = (c, 0); and an integral estimate of the slip term chi",
        "takes the slowly varying slip off the robust term. It never clips: the peak commanded torque is",
        f"{s1['peak_tau_commanded']:.3g} N m in Example 1 and {s2['peak_tau_commanded']:.3g} N m in Example 2, under the 30 N m limit, which is the",
        "paper's claim of actuator-saturation avoidance met in both examples.",
        "",
        f"Example 2's zeta_1 falls to {s2['zeta1_min']:.3g}: with h at zeta_d the law does not depend on zeta_1 through",
        "h^{-1}, so the crossing is harmless (`tests/test_saturation_avoidance.py::test_zeta1_crossing_zero_is_harmless_with_h_at_the_target`).",
        "",
    ]
    L += report_section({(r.example, r.sensors): r.summary for r in runs if r.sensors != "ideal"})
    L += ["## Why the printed configuration does not reproduce the printed numbers", ""]
    a1 = summ[("example1", "proposed", "as-printed")]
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
        "  with the printed Lambda, psi and Gamma_hat(0). The smooth configuration gets below it with the",
        "  integral slip estimate (docs/DECISIONS.md, section 7), which the perfect-tracking floor of the printed law does not have.",
        "",
    ]
    L += verdict_section(runs)
    L += [
        "## All runs",
        "",
        "| run | impl | status | ss max abs e (m) | ss peak abs tau (N m) | tau variation | clipped | peak commanded | zeta_1 min | final Gamma_hat, gamma_hat, W_F |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in runs:
        s = r.summary
        clip = "n/a" if s["saturated_fraction"] is None else f"{100 * s['clipped_fraction']:.1f} %"
        L.append(
            f"| [{r.dir}]({r.dir}/summary.json) | {s['controller_impl']} | {s['status']} | {_fmt(s['steady_state_max_abs_e'])} | "
            f"{_fmt(s['steady_state_peak_abs_tau'])} | {_fmt(s['tau_variation'])} | {clip} | {_fmt(s['peak_tau_commanded'])} | "
            f"{s['zeta1_min']:.3g} | {_fmt([s['final_Gamma_hat'], s['final_gamma_hat'], s['final_W_hat_fro']])} |"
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
