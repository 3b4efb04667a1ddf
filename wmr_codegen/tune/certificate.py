"""The certificate: a fresh Monte Carlo sweep of the tuned file, drawn with a seed the search never saw.

Its spec is written beside it (certificate.toml beside certificate/) and run by the plain sweep
(wmr_codegen.sim.sweep.sweep, every number of the configuration compiled in), so
`wmr-codegen sweep --spec certificate.toml --out DIR` gives the same rows. What it states:
success per bound among the feasible runs (sim.feasibility), success overall, the worst runs by
margin with their rerun commands, and the bounds that 95 % and all of the feasible runs meet.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from wmr_codegen.sim.sweep.judge import finished
from wmr_codegen.tune import bounds as bnd

N_WORST = 10
SHARE = 0.95


def summarize(df, b: dict, name: str) -> dict:
    """Per bound: the share of the feasible runs of controller `name` that meet it; overall success; the
    figures that SHARE and all of the feasible runs stay within (the nearest bounds met)."""
    g = df[df["controller"] == name]
    feas = g["feasible"].astype(bool).to_numpy()
    m = bnd.margins(g, b)
    fig = bnd.figures(g)
    ok = finished(g).to_numpy()  # ran to its end
    att = bnd.attainable(g, b)
    out = {"runs": int(len(g)), "feasible": int(feas.sum()), "success_overall": float(g["success"].mean()) if len(g) else 0.0,
           "success_feasible": float(g.loc[feas, "success"].mean()) if feas.any() else 0.0, "attainable": int(att.sum()),
           "success_attainable": float(g.loc[att, "success"].mean()) if att.any() else 0.0, "per_bound": {}, "met_by_share": {},
           "met_by_all": {}}
    for k, v in m.items():
        out["per_bound"][k] = float(np.mean(v[feas] >= 0)) if feas.any() else 0.0
        vals = np.where(ok, fig[k], np.inf)[feas]
        out["met_by_share"][k] = float(np.quantile(vals, SHARE)) if feas.any() else float("nan")
        out["met_by_all"][k] = float(np.max(vals)) if feas.any() else float("nan")
    per_run = np.min(np.vstack(list(m.values())), axis=0)
    order = np.lexsort((g["run_id"].to_numpy(), per_run))  # worst margin first, then run id
    out["worst_rows"] = [int(i) for i in g.index.to_numpy()[order[:N_WORST]]]
    out["worst_margins"] = [float(per_run[i]) for i in order[:N_WORST]]
    return out


def worst_lines(df, spec, summary: dict, out: Path, model_params: dict) -> list[str]:
    """The worst runs of the certificate, each with the `simulate` command that reruns it alone."""
    from wmr_codegen.sim.sweep.report import rerun_command, write_params_file, write_sensors_file

    lines = []
    for idx, margin in zip(summary["worst_rows"], summary["worst_margins"]):
        row = df.loc[idx]
        rid = int(row["run_id"])
        pfile = out / "worst" / f"run-{rid}.toml"
        has = write_params_file(row, model_params, pfile)
        sfile = out / "worst" / f"run-{rid}-sensors.toml"
        sensors = str(sfile.resolve()) if write_sensors_file(row, spec, sfile) else None
        sc = f", {Path(str(row['scenario'])).stem}" if "scenario" in row else ""
        lines += [f"- run {rid}{sc}: worst margin {margin:+.3f}, {'feasible' if row['feasible'] else 'infeasible'}, "
                  f"slip x{row['slip_scale']:.3f}, m_c x{row['m_c_factor']:.3f}, I_c x{row['I_c_factor']:.3f}",
                  f"  `{rerun_command(row, spec, str(pfile.resolve()) if has else None, sensors)}`"]
    return lines
