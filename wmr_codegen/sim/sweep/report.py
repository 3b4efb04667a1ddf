"""report.md and the figures of a sweep: where each controller fails, at a glance."""
from __future__ import annotations

import shlex
from pathlib import Path

import numpy as np

from wmr_codegen.sim.sweep.spec import Spec

N_WORST = 10
N_BINS = 8


def _label(col: str) -> str:
    return col.replace("_factor", " (factor on the table)").replace("_", " ")


def _err(df):
    """The larger steady-state max|e| of each row; inf for a run that did not reach its end."""
    return np.maximum(df["steady_state_max_abs_e_1"], df["steady_state_max_abs_e_2"]).where(df["finished"].astype(bool), np.inf)


def n_bins(runs: int, per_bin: int = 4) -> int:
    """Bins for `runs` runs of one controller: about `per_bin` runs each, from 2 to N_BINS, so that a
    rate per bin is a rate and not one run's 0 or 1."""
    return int(np.clip(runs // per_bin, 2, N_BINS))


def _bins(x: np.ndarray, n: int = N_BINS) -> np.ndarray:
    lo, hi = float(np.min(x)), float(np.max(x))
    return np.linspace(lo, hi if hi > lo else lo + 1.0, n + 1)


def plot_success_vs_factors(df, spec: Spec, path: Path, feasible_only: bool = False) -> bool:
    """Success rate per bin of each swept input, one line per controller; the grey bars are the share
    of infeasible runs in the bin (sim.feasibility). feasible_only: the rate among the feasible runs."""
    import matplotlib.pyplot as plt

    swept = spec.swept()
    if not swept or (feasible_only and ("feasible" not in df or not df["feasible"].any())):
        return False
    infeasible = ~df["feasible"].astype(bool) if "feasible" in df else None
    n_ctrl = df["controller"].nunique()
    nb = n_bins(len(df) // max(1, n_ctrl))
    cols = min(3, len(swept))
    rows = -(-len(swept) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    # Distinct markers and dashes, largest first, so that controllers with equal rates stay visible.
    styles = [("o", "-", 6), ("s", "--", 5), ("^", "-.", 4), ("v", ":", 3), ("D", "-", 2.5)]
    for ax, col in zip(axes.flat, swept):
        edges = _bins(df[col].to_numpy(), nb)
        mid = 0.5 * (edges[1:] + edges[:-1])
        width = float(edges[1] - edges[0])
        if infeasible is not None and infeasible.any():
            # On an axis of its own (right, grey): a share of runs, not a success rate.
            share_ax = ax.twinx()
            idx_all = np.clip(np.digitize(df[col].to_numpy(), edges) - 1, 0, len(mid) - 1)
            share = [infeasible.to_numpy()[idx_all == i].mean() if np.any(idx_all == i) else 0.0 for i in range(len(mid))]
            share_ax.bar(mid, share, width=np.diff(edges), color="0.9", edgecolor="0.75", hatch="//", zorder=0)
            share_ax.set_ylim(0.0, 1.0)
            share_ax.set_ylabel("infeasible share (bars)", color="0.45", fontsize=8)
            share_ax.tick_params(axis="y", colors="0.45", labelsize=7)
            ax.set_zorder(share_ax.get_zorder() + 1)
            ax.patch.set_visible(False)
        for k, (name, g) in enumerate(df.groupby("controller", sort=False)):
            if feasible_only:
                g = g[g["feasible"].astype(bool)]
            idx = np.clip(np.digitize(g[col].to_numpy(), edges) - 1, 0, len(mid) - 1)
            rate = [g["success"].to_numpy()[idx == i].mean() if np.any(idx == i) else np.nan for i in range(len(mid))]
            marker, dash, size = styles[k % len(styles)]
            # Each controller a little off the bin's centre, so that equal rates do not hide each other.
            dodge = (k - (n_ctrl - 1) / 2) * 0.5 * width / max(n_ctrl, 1)
            ax.plot(mid + dodge, rate, marker=marker, ls=dash, label=name, ms=size, lw=1.2, mfc="none" if k % 2 else None)
        ax.set(xlabel=_label(col), ylabel="success among feasible runs" if feasible_only else "success rate", ylim=(-0.05, 1.05))
        ax.ticklabel_format(axis="x", style="sci", scilimits=(-2, 3))
        ax.locator_params(axis="x", nbins=5)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(swept):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8)
    what = "success among feasible runs" if feasible_only else "success rate"
    per_bin = len(df) / max(1, n_ctrl) / nb
    fig.suptitle(f"{spec.name}: {what} against each swept input ({nb} bins of about {per_bin:.0f} runs a controller"
                 + ("; hatched grey bars, right axis: share of infeasible runs)" if infeasible is not None and infeasible.any() else ")"))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def plot_heatmap(df, spec: Spec, path: Path) -> bool:
    """Median steady-state max|e| over mass factor x slip factor, one panel per controller."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    mx, sy = "m_c_factor", "slip_scale"
    if mx not in spec.swept() or sy not in spec.swept():
        return False
    ctrls = list(dict.fromkeys(df["controller"]))
    fig, axes = plt.subplots(1, len(ctrls), figsize=(4.6 * len(ctrls), 4.0), squeeze=False, layout="constrained")
    nb = n_bins(int(np.sqrt(len(df) / max(1, len(ctrls)))), per_bin=1)  # about a run a cell or more
    ex, ey = _bins(df[mx].to_numpy(), nb), _bins(df[sy].to_numpy(), nb)
    err = _err(df).clip(upper=1e3).to_numpy()
    finite = err[np.isfinite(err) & (err > 0)]
    vmin = max(float(finite.min()), 1e-4) if finite.size else 1e-4
    vmax = max(float(finite.max()), vmin * 10) if finite.size else 1.0
    for ax, name in zip(axes.flat, ctrls):
        g = df["controller"] == name
        ix = np.clip(np.digitize(df.loc[g, mx], ex) - 1, 0, nb - 1)
        iy = np.clip(np.digitize(df.loc[g, sy], ey) - 1, 0, nb - 1)
        grid = np.full((nb, nb), np.nan)
        e = err[g.to_numpy()]
        for i in range(nb):
            for j in range(nb):
                sel = (ix == i) & (iy == j)
                if sel.any():
                    grid[j, i] = np.median(e[sel])
        # An empty bin stays blank (hatched); a diverged run counts as the top of the scale (err is inf, clipped).
        ax.set_facecolor("white")
        ax.fill_between([ex[0], ex[-1]], ey[0], ey[-1], hatch="//", facecolor="none", edgecolor="0.8", lw=0)
        im = ax.pcolormesh(ex, ey, np.ma.masked_invalid(grid), norm=LogNorm(vmin, vmax), cmap="viridis")
        if "feasible" in df:  # cells where most runs are infeasible: outlined in red
            inf = ~df.loc[g, "feasible"].astype(bool).to_numpy()
            for i in range(nb):
                for j in range(nb):
                    sel = (ix == i) & (iy == j)
                    if sel.any() and inf[sel].mean() > 0.5:
                        ax.add_patch(plt.Rectangle((ex[i], ey[j]), ex[i + 1] - ex[i], ey[j + 1] - ey[j], fill=False,
                                                   hatch="xx", edgecolor="red", lw=0.8))
        ax.set(xlabel="m_c factor", ylabel="slip factor on (31)", title=name)
    fig.colorbar(im, ax=axes.ravel().tolist(), label="median steady-state max|e| (m)")
    fig.suptitle(f"{spec.name}: steady-state error over mass x slip (a diverged run is the top of the scale; grey hatch: no run; "
                 "red hatch: mostly infeasible)")
    fig.savefig(path, dpi=110)  # the constrained layout fits it; bbox_inches="tight" would draw it twice
    plt.close(fig)
    return True


def plot_cdf(df, spec: Spec, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8), layout="constrained")
    for name, g in df.groupby("controller", sort=False):
        e = np.sort(_err(g).to_numpy())
        # From share 0 at the smallest error: with few runs the first step would otherwise start the axis.
        finite = e[np.isfinite(e)]
        x = np.r_[finite[0] if finite.size else np.nan, np.where(np.isfinite(e), e, np.nan)]
        ax.step(x, np.arange(0, e.size + 1) / e.size, where="post", label=f"{name} ({e.size} runs)")
    ax.axvline(spec.success["max_abs_e"], color="k", ls=":", lw=1, label="success bound")
    ax.set(xscale="log", xlabel="steady-state max|e| (m)", ylabel="share of runs at or below", ylim=(0.0, 1.02),
           title=f"{spec.name}: error distribution per controller\n(diverged runs never reach the top)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def rerun_command(row, spec: Spec, params_file: str | None, sensors_file: str | None = None) -> str:
    """The `simulate` command line that reruns one sweep row alone and gives the same numbers."""
    c = next(c for c in spec.controllers if c.name == row["controller"])
    scenario = row["scenario"] if "scenario" in row and isinstance(row["scenario"], str) else spec.scenario
    args = ["wmr-codegen", "simulate", "--scenario", scenario, "--config", c.config]
    if c.law:
        args += ["--controller", c.law]
    if spec.model:
        args += ["--model", spec.model]
    if params_file:
        args += ["--params", params_file]
    if spec.duration:
        args += ["--duration", repr(float(spec.duration))]
    args += ["--rate", repr(float(spec.rate)), "--slip-scale", repr(float(row["slip_scale"])),
             "--tau-max", repr(float(row["tau_max_applied"])),
             # OPTION=VALUE: argparse would take a leading minus sign for an option
             "--initial-pose=" + ",".join(repr(float(row[k])) for k in ("x0", "y0", "theta0"))]
    args += ["--tau-dist=" + ",".join(repr(float(row[f"tau_dist_{k}_applied"])) for k in ("R", "L"))]
    noise = [float(row.get(f"noise_{k}", 0.0) or 0.0) for k in ("position", "heading", "wheel_speed")]
    if any(noise):
        args += ["--noise=" + ",".join(repr(v) for v in noise), "--seed", str(int(row["seed"]))]
    if spec.sensors not in (None, "ideal"):
        args += ["--sensors", sensors_file or spec.sensors, "--seed", str(int(row["seed"]))]
    args += ["--tracking-bound", ",".join(repr(float(v)) for v in spec.status_bound())]  # the status's bound
    if "feasible" in row and not bool(row["feasible"]):
        args += ["--allow-infeasible"]  # simulate refuses it otherwise; its status then says infeasible, as the row's
    args += ["--out", f"rerun/run-{int(row['run_id'])}"]
    return shlex.join(args)


def write_params_file(row, model_params: dict, path: Path) -> bool:
    """The plant's parameter table of one row (TOML, the Table 1 keys); False if it is the nominal one."""
    from wmr_codegen.unmodeled import KEYS

    factors = {k: float(row[f"{k}_factor"]) for k in model_params if f"{k}_factor" in row}
    drawn = {k: float(row[k]) for k in KEYS if k in row}  # the plant's unmodeled dynamics, absolute
    if not factors and not drawn:
        return False
    lines = [f"# plant parameters of sweep run {int(row['run_id'])}: the model's table times the drawn factors"]
    for k, v in model_params.items():
        lines.append(f"{k} = {float(v) * factors.get(k, 1.0)!r}")
    lines += [f"{k} = {v!r}" for k, v in drawn.items() if v or k != "motor_top_speed"]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return True


def write_sensors_file(row, spec: Spec, path: Path) -> bool:
    """The row's sensor suite (the spec's with its [vary.sensors] values) as a sensors TOML; False if none varied."""
    from wmr_codegen.sensors.suite import load_suite
    from wmr_codegen.sim.sweep.spec import row_sensors

    suite = row_sensors(row, load_suite(spec.sensors)) if spec.sensors else None
    if suite is None:
        return False
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(suite.to_toml(f"sensors of sweep run {int(row['run_id'])}: {Path(spec.sensors).stem} with the row's values"))
    return True


def status_lines(df, spec: Spec) -> list[str]:
    """The share of each status (sim.verdict) per controller (and scenario): ok only within the tracking bound."""
    from wmr_codegen.sim.verdict import STATUSES

    keys = ["controller", "scenario"] if "scenario" in df else ["controller"]
    seen = [st for st in STATUSES if (df["status"] == st).any()]
    bound = spec.status_bound()
    e = spec.success["max_abs_e"]
    capped = bound != (e, spec.success.get("max_abs_e_2", e))  # status_bound_of: ok never means more than 1 m
    source = ("the spec's tracking_bound" if spec.tracking_bound is not None
              else "the [success] max_abs_e" + (", at most 1 m" if capped else ""))
    lines = ["", "## Status", "",
             f"A row's status is `ok` only when its steady-state max\\|e\\| is within the tracking bound [{bound[0]:g}, {bound[1]:g}] m "
             f"({source}); "
             "otherwise it says what happened, as `simulate` does (wmr_codegen/sim/verdict.py): the wheel-speed bound "
             "held v_d, the torque was at the limit, the estimator diverged, the run was infeasible, or it stopped.", "",
             "| " + " | ".join(keys) + " | " + " | ".join(seen) + " |", "| " + " | ".join("---" for _ in keys) + " | "
             + " | ".join("---:" for _ in seen) + " |"]
    for name, g in df.groupby(keys, sort=False):
        name = name if isinstance(name, tuple) else (name,)
        lines.append("| " + " | ".join(str(n if not isinstance(n, str) or "/" not in n else Path(n).stem) for n in name) + " | "
                     + " | ".join(f"{100 * (g['status'] == st).mean():.1f} %" for st in seen) + " |")
    return lines


def feasibility_lines(df) -> list[str]:
    """Success among the feasible runs and overall, per controller (and scenario): sim.feasibility
    judges whether any controller within the robot's wheel-speed bound and torque limit can track."""
    if "feasible" not in df:
        return []
    from wmr_codegen.sim.feasibility import SPEED_MARGIN, TORQUE_MARGIN

    keys = ["controller", "scenario"] if "scenario" in df else ["controller"]
    lines = ["", "## Success among the feasible runs", "",
             f"A run is feasible when perfect tracking needs no wheel faster than {SPEED_MARGIN:g} x the wheel-speed bound "
             f"(0.9 x the motor's top speed, else the configuration's v_max) and no more than {TORQUE_MARGIN:g} of the torque "
             "available at the wheel's speed, in the steady-state window (wmr_codegen/sim/feasibility.py, DECISIONS section 15). "
             "An infeasible run fails for every controller bounded like these, so it says nothing about the controller.", "",
             "| " + " | ".join(keys) + " | runs | feasible | success overall | success among feasible | "
             "median steady-state max\\|e\\| of the feasible (m) |", "| " + " | ".join("---" for _ in keys) + " | ---: | ---: | ---: | ---: | ---: |"]
    for name, g in df.groupby(keys, sort=False):
        name = name if isinstance(name, tuple) else (name,)
        feas = g["feasible"].astype(bool)
        e = _err(g[feas])
        fin = e[np.isfinite(e)]
        among = f"{100 * g.loc[feas, 'success'].mean():.1f} %" if feas.any() else "none feasible"
        lines.append("| " + " | ".join(str(n if not isinstance(n, str) or "/" not in n else Path(n).stem) for n in name)
                     + f" | {len(g)} | {int(feas.sum())} | {100 * g['success'].mean():.1f} % | {among} | "
                     f"{(np.median(fin) if len(fin) else float('nan')):.4g} |")
    return lines


def write_report(df, spec: Spec, out: Path, model_params: dict, wall_s: float, computed_chunks: int) -> Path:
    import matplotlib

    matplotlib.use("Agg")

    figs = []
    if plot_success_vs_factors(df, spec, out / "success_vs_factors.png"):
        figs.append(("Success rate against each swept input", "success_vs_factors.png"))
    if plot_success_vs_factors(df, spec, out / "feasible_success_vs_factors.png", feasible_only=True):
        figs.append(("Success among the feasible runs against each swept input", "feasible_success_vs_factors.png"))
    if plot_heatmap(df, spec, out / "error_heatmap_mass_slip.png"):
        figs.append(("Steady-state error over mass factor x slip factor", "error_heatmap_mass_slip.png"))
    plot_cdf(df, spec, out / "error_cdf.png")
    figs.append(("Error distribution per controller", "error_cdf.png"))

    s = spec.success
    crit = ["the run reached its end (every sample finite)", (f"steady-state max|e| of both components <= {s['max_abs_e']:g} m" if "max_abs_e_2" not in s else
                                                   f"steady-state max|e| <= [{s['max_abs_e']:g}, {s['max_abs_e_2']:g}] m"),
            f"steady-state peak |tau| (applied) <= {s['max_abs_tau']:g} N m"]
    if "max_saturated_fraction" in s:
        crit.append(f"steady-state share of clipped samples <= {s['max_saturated_fraction']:g}")
    if "max_tau_variation" in s:
        crit.append(f"steady-state tau variation <= {s['max_tau_variation']:g} N m per sample")
    if "max_clipped_fraction" in s:
        crit.append(f"share of all samples clipped (the transient too) <= {s['max_clipped_fraction']:g}")
    lines = [f"# Sweep `{spec.name}`", "",
             f"{len(df)} closed loops: {spec.points} design points x {len(spec.controllers)} controllers"
             f"{f' x {len(spec.scenarios)} scenarios' if spec.scenarios else ''}, scenario "
             f"{', '.join(f'`{Path(n).name}`' for n in (spec.scenarios or (spec.scenario,)))}, {df['backend'].iloc[0] if len(df) else '?'} loop, rate {spec.rate:g} Hz. "
             f"Design: scrambled Sobol (scipy.stats.qmc), seed {spec.seed}. This call computed {computed_chunks} chunks in {wall_s:.1f} s.",
             "", "## Success", "", "A run succeeds when: " + "; ".join(crit) + ". The share of steady-state samples at "
             "the actuator limit and the torque variation per sample (metrics.py) tell a controller that works from one "
             "that chatters at the limit. A row's `status` is the tracking verdict of `simulate` (section Status below).", "",
             "| controller | runs | success | stopped | median steady-state max\\|e\\| (m) | 95th percentile (m) | "
             "median steady-state share at the limit | median torque variation (N m/sample) |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, g in df.groupby("controller", sort=False):
        e = _err(g)
        fin = e[np.isfinite(e)]
        lines.append(f"| {name} | {len(g)} | {100 * g['success'].mean():.1f} % | {int((~g['finished'].astype(bool)).sum())} | "
                     f"{(np.median(fin) if len(fin) else float('nan')):.4g} | {(np.percentile(fin, 95) if len(fin) else float('nan')):.4g} | "
                     f"{g['steady_state_saturated_fraction'].astype(float).median():.3g} | "
                     f"{np.maximum(g['tau_variation_R'], g['tau_variation_L']).median():.3g} |")
    lines += status_lines(df, spec)
    lines += feasibility_lines(df)
    lines += ["", "## What varied", "", "| input | distribution |", "| --- | --- |"]
    for k, d in spec.factors.items():
        lines.append(f"| {_label(k)} | {d.describe()} |")
    for title, name in figs:
        lines += ["", f"## {title}", "", f"![{title}]({name})"]
    lines += ["", f"## The {N_WORST} worst runs", "",
              "Ranked by steady-state max|e| (diverged first). Each command reruns the row alone through `simulate` "
              "and gives the same numbers; `worst/run-ID.toml` is its plant's parameter table, `worst/run-ID-sensors.toml` "
              "its sensor suite when the spec varies it.", ""]
    worst = df.assign(_e=_err(df)).sort_values(["_e", "run_id"], ascending=[False, True]).head(N_WORST)
    for _, row in worst.iterrows():
        pfile = out / "worst" / f"run-{int(row['run_id'])}.toml"
        has = write_params_file(row, model_params, pfile)
        sfile = out / "worst" / f"run-{int(row['run_id'])}-sensors.toml"
        sensors_file = str(sfile.resolve()) if write_sensors_file(row, spec, sfile) else None
        e = row["_e"]
        what = f"stopped at t = {row['t_reached']:.3f} s" if not bool(row["finished"]) else f"max|e| = {e:.4g} m"
        what += f", status {row['status']}"
        lines += [f"- run {int(row['run_id'])}, {row['controller']}: {what}",
                  f"  `{rerun_command(row, spec, str(pfile.resolve()) if has else None, sensors_file)}`"]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
