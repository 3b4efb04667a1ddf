"""tune/report.md: convergence, margins per bound, the knobs that moved, the certificate, the frontier."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from wmr_codegen.fsutil import write_file_atomically
from wmr_codegen.tune import bounds as bnd
from wmr_codegen.tune import certificate


def plot_convergence(rows: list[dict], path: Path) -> None:
    """Each trial's objective and worst margin, and the best objective so far; the zero line is the bounds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.array([r["number"] for r in rows])
    w = np.array([max(r["worst"], bnd.FLOOR) for r in rows])
    o = np.array([max(r["objective"], bnd.FLOOR) for r in rows])
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(n, o, ".", ms=4, color="0.6", label="trial: objective")
    ax.plot(n, np.maximum.accumulate(o), "-", lw=1.6, label="best objective so far")
    ax.plot(n, w, "x", ms=3, color="C3", alpha=0.5, label="trial: worst run's margin")
    ax.axhline(0.0, color="k", lw=0.8, ls="--", label="the bounds")
    low = max(-3.0, min(float(np.min(o)), float(np.percentile(w, 25))) - 0.05)
    ax.set(xlabel="trial", ylabel="normalised margin", ylim=(low, max(0.2, float(np.max(o)) + 0.05)))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_frontier(rows: list[dict], b: dict, path: Path, xkey: str, ykey: str) -> list[dict]:
    """The trials' worst figures, two bounds against each other, and their non-dominated front."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = [(r["worst_figures"].get(xkey, np.inf), r["worst_figures"].get(ykey, np.inf), r) for r in rows if r.get("worst_figures")]
    pts = [(x, y, r) for x, y, r in pts if np.isfinite(x) and np.isfinite(y)]
    front = [p for p in pts if not any(q[0] <= p[0] and q[1] <= p[1] and (q[0] < p[0] or q[1] < p[1]) for q in pts)]
    front.sort(key=lambda p: p[0])
    fig, ax = plt.subplots(figsize=(6, 4))
    if pts:
        ax.loglog([p[0] for p in pts], [p[1] for p in pts], ".", color="0.65", ms=4, label="trials (worst run)")
        ax.loglog([p[0] for p in front], [p[1] for p in front], "o-", ms=4, label="non-dominated")
    ax.axvline(bnd.bound_of(b, xkey), color="k", ls="--", lw=0.8)
    ax.axhline(bnd.bound_of(b, ykey), color="k", ls="--", lw=0.8, label="the bounds")
    label = {k: f"{lab} ({u})" if u else lab for k, lab, u in bnd.BOUNDS}
    ax.set(xlabel="worst " + label[xkey], ylabel="worst " + label[ykey])
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [p[2] for p in front]


def _fmt(v) -> str:
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else f"{v:.4g}"


def write(out: Path, req, problem, rows, best, start_score, df, cert_spec, dims, x0, scales, alpha, ran, t_search) -> dict:
    """report.md and report.json of a finished search."""
    from wmr_codegen.model import Model
    from wmr_codegen.sim.sweep.spec import load_spec

    b = problem.bounds
    plot_convergence(rows, out / "convergence.png")
    label = {k: f"{lab} ({u})" if u else lab for k, lab, u in bnd.BOUNDS}
    keys = [k for k, _, _ in bnd.BOUNDS if k in best["per_bound"]]
    spec = load_spec(cert_spec) if cert_spec is not None else None
    cert = {c.name: certificate.summarize(df, b, c.name) for c in spec.controllers} if spec is not None else {}
    model = Model.load(problem.model)
    lines = [f"# Tuned controller: `{Path(req.start or 'the packaged default').stem}` -> `tuned.toml`", "",
             f"Robot `{problem.model}`; sensors `{req.sensors}` with the firmware's EKF; scenarios "
             f"{', '.join(f'`{Path(s).stem}`' for s in problem.scenarios)}; {problem.rate:g} Hz; torque limit {problem.tau_max:g} N m.",
             f"Bounds `{problem.bounds_name}`: {bnd.describe(b)}.",
             f"Robustness set of the search: {req.points} design points a scenario (scrambled Sobol, seed {req.seed}): masses "
             f"x{list(problem.mass)}, inertias x{list(problem.inertia)}, slip x{list(problem.slip)}, the sensors' noise drawn per point; "
             "and each scenario as printed on the robot as its table says.",
             f"Search: Optuna {req.sampler}, seed {req.seed}, {len(rows)} trials ({ran} in this call), {t_search:.0f} s; the knobs "
             "are run-time inputs of one compiled loop. Each feasible run's margin is its worst over the bounds of 1 - figure/bound "
             "(-ln(figure/bound) beyond the bound); the objective is " + {
                 "clipped": f"the mean of the attainable runs' margins clipped to [-1, {req.target:g}]",
                 "bounds": f"the mean over the attainable runs and every bound of the margins clipped to [-3, {req.target:g}]"}.get(
                 req.objective, "the worst attainable run's margin, plus a hundredth of their mean as a tie-break") + ".", "",
             "## Convergence", "", "![convergence](convergence.png)", "",
             "## Margins per bound on the search's set (worst over the attainable runs)", "",
             "| bound | limit | start | tuned (trial %d) |" % best["number"], "| --- | ---: | ---: | ---: |"]
    lines.append(f"| objective ({req.objective}) | | {_fmt(start_score['objective'])} | {_fmt(best['objective'])} |")
    for k in keys:
        lines.append(f"| {label[k]} | {bnd.bound_of(b, k):g} | {_fmt(start_score['per_bound'].get(k))} | {_fmt(best['per_bound'][k])} |")
    lines += [f"| **worst** | | {_fmt(start_score['worst'])} | {_fmt(best['worst'])} |",
              f"| attainable runs within every bound | | {100 * start_score['success_feasible']:.0f} % | {100 * best['success_feasible']:.0f} % |",
              "", "## The knobs (in the robot's units where the range is)", "",
              "| knob | unit | range | start | tuned | tuned / start |", "| --- | --- | --- | ---: | ---: | ---: |"]
    from wmr_codegen.controller.scales import RULES, UNITS_TEXT

    for d in dims:
        unit = UNITS_TEXT[RULES[d.key][1]] if d.rel else "absolute"
        s, t = x0[d.knob], best["params"][d.knob]
        lines.append(f"| {d.key} | {unit} | [{d.low:g}, {d.high:g}] | {s:.4g} | {t:.4g} | {t / s:.3g} |")
    lines += _certificate_lines(df, spec, cert, cert_spec, req, b, keys, label, out, model) if spec is not None else [
        "", "## Certificate", "", "Not made (certify=False)."]
    reached = best["worst"] >= 0
    front = []
    if not reached:
        front = plot_frontier(rows, b, out / "frontier.png", "max_abs_e_2", "max_tau_variation")
        lines += ["", "## Out of reach: the frontier the search found", "",
                  f"No trial met every bound on every feasible run of the search's set (best worst margin {best['worst']:+.3f}). "
                  "The figure is each trial's worst lateral error against its worst torque variation; the table its "
                  "non-dominated trials with the bounds each meets on the search's set (its worst figures).", "",
                  "![frontier](frontier.png)", "", "| trial | " + " | ".join(label[k] for k in keys) + " |",
                  "| ---: | " + " | ".join("---:" for _ in keys) + " |"]
        for r in front[:12]:
            lines.append(f"| {r['number']} | " + " | ".join(_fmt(r['worst_figures'].get(k)) for k in keys) + " |")
    lines += ["", "## Firmware", "", "```", f"wmr-codegen generate --params TABLE --config {out / 'tuned.toml'} --out DIR",
              f"wmr-codegen pil --model DIR --config {out / 'tuned.toml'} --scenario {Path(problem.scenarios[0]).stem} --sensors {req.sensors}",
              "```", ""]
    write_file_atomically(out / "report.md", ("\n".join(lines) + "\n").encode())
    facts = {"best": best, "start": start_score, "certificate": {k: {kk: vv for kk, vv in v.items() if kk not in ("worst_rows",)}
                                                                  for k, v in cert.items()},
             "reached_on_search_set": reached, "trials": len(rows), "frontier": [r["number"] for r in front]}
    write_file_atomically(out / "report.json", (json.dumps(facts, indent=2, default=float) + "\n").encode())
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["number", "objective", "worst", *[f"margin_{k}" for k in keys], *[d.knob for d in dims]])
    for r in rows:
        w.writerow([r["number"], r["objective"], r["worst"], *[r["per_bound"].get(k, "") for k in keys], *[r["params"][d.knob] for d in dims]])
    write_file_atomically(out / "trials.csv", buf.getvalue().encode())
    return facts


def _certificate_lines(df, spec, cert, cert_spec, req, b, keys, label, out, model) -> list[str]:
    tuned = cert["tuned"]
    lines = ["", "## Certificate", "",
              f"A fresh sweep of `tuned.toml` drawn with seed {spec.seed} (the search's was {req.seed}): {spec.points} design points "
              f"a scenario, the plain compiled loop (every number a constant). `certificate.toml` is its spec: "
              f"`wmr-codegen sweep --spec {cert_spec} --out DIR` gives the same rows; `certificate/report.md` is that sweep's report.", "",
              "| controller | runs | feasible | success among feasible | attainable | success among attainable | overall | "
              + " | ".join(label[k] for k in keys) + " |",
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: | " + " | ".join("---:" for _ in keys) + " |"]
    for name, c in cert.items():
        lines.append(f"| {name} | {c['runs']} | {c['feasible']} | {100 * c['success_feasible']:.1f} % | {c['attainable']} | "
                     f"{100 * c['success_attainable']:.1f} % | {100 * c['success_overall']:.1f} % | "
                     + " | ".join(f"{100 * c['per_bound'][k]:.1f} %" for k in keys) + " |")
    lines += ["", "Feasible: perfect tracking stays within the robot's wheel-speed bound and torque limit (sim.feasibility). "
              "Attainable: feasible, and perfect tracking needs no more steady-state torque than the peak bound; on the other "
              "runs no controller meets the bounds. The columns per bound are the share of the feasible runs within that bound "
              "alone.", "",
              f"What the feasible runs of `tuned.toml` stay within (the nearest bounds it meets): {int(100 * certificate.SHARE)} % of them / all of them:", "",
              "| figure | bound | 95 % of the feasible | all the feasible |", "| --- | ---: | ---: | ---: |"]
    for k in keys:
        lines.append(f"| {label[k]} | {bnd.bound_of(b, k):g} | {_fmt(tuned['met_by_share'][k])} | {_fmt(tuned['met_by_all'][k])} |")
    lines += ["", f"### The {certificate.N_WORST} worst runs of tuned.toml", ""]
    lines += certificate.worst_lines(df, spec, tuned, out / "certificate", model.params)
    return lines
