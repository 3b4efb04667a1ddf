"""The verdicts part of `reproduce`: each run judged as `simulate` judges one (sim.verdict).

A run of the reproduction that does not track is a finding of it, not a failure: the report
lists every run's status and what happened, and says so of the paper's printed configuration.
"""
from __future__ import annotations

from wmr_codegen.model import Model
from wmr_codegen.sim.reproduce_sensors import fmt as _fmt


def criteria(model: Model, r):
    """The run's criteria (sim.verdict), with its feasibility assessed as simulate assesses a run
    (sim.feasibility; the runs of one scenario and limits share it). Nothing is refused: a run the
    paper asks for runs, and its status says whether it was feasible."""
    from wmr_codegen.sensors.suite import load_suite
    from wmr_codegen.sim.feasibility import check_before_run
    from wmr_codegen.sim.verdict import criteria_for

    feasibility = check_before_run(r.scenario, model, r.config, unmodeled=model.unmodeled, allow=True)
    return criteria_for(r.scenario, r.config, load_suite(r.sensors), feasibility)


def verdict_section(runs: list) -> list[str]:
    """Markdown: whether each run tracks, its status as `simulate` would give it (sim.verdict)."""
    bounds = sorted({tuple(r.summary["tracking_bound"]) for r in runs})
    tracking = [r for r in runs if r.summary["status"] == "ok"]
    L = ["## Does each run track?", "",
         "Each run is judged as `wmr-codegen simulate` judges one: `ok` only when its steady-state max|e| is within "
         f"the tracking bound ({', '.join(_fmt(list(b)) for b in bounds)} m, the scenario's), otherwise the status says "
         "what happened (wmr_codegen/sim/verdict.py). Runs that do not track are findings of the reproduction, not "
         f"failures of it: {len(tracking)} of {len(runs)} runs track.", "",
         "| run | status | what happened |", "| --- | --- | --- |"]
    for r in runs:
        s = r.summary
        L.append(f"| {r.dir} | {'ok' if s['status'] == 'ok' else '**' + s['status'] + '**'} | {s['message']} |")
    printed = next((r for r in runs if (r.example, r.controller, r.variant) == ("example1", "proposed", "as-printed")), None)
    if printed is not None and printed.summary["status"] != "ok":
        L += ["", f"The paper's printed configuration does not track Example 1 to the paper's figure: status "
              f"`{printed.summary['status']}`, {printed.summary['message']} (the slip floor above says why)."]
    L.append("")
    return L
