"""The sensors part of `reproduce`: the default configuration on the lab and field suites.

Each example runs once per raw suite with the float32 C controller in the loop (the exported
firmware) behind the EKF firmware, and the report judges it by the rows of docs/DECISIONS.md, "Sensors in the loop": the row of
its suite, every figure from every sample, the error the plant's true one.
"""
from __future__ import annotations

SUITES = ("lab", "field")
# The bounds per suite (the ideal, lab and field rows): (max |e| per component, ss peak |tau|, tau variation), no sample at the limit.
BOUNDS = {"ideal": ([0.025, 0.013], 2.0, 0.05), "lab": ([0.025, 0.013], 5.0, 0.05), "field": ([0.05, 0.05], 10.0, 0.1)}
ESTIMATOR_GOAL = {"lab": 1e-3, "field": 1e-2}  # m, steady-state RMS of the position estimate


def fmt(v) -> str:
    """A figure (or a pair) to three significant digits, as the report prints it; None is n/a."""
    if v is None:
        return "n/a"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(f"{x:.3g}" for x in v) + "]"
    return f"{v:.3g}"


_fmt = fmt


def meets(suite: str, s: dict) -> bool:
    e, peak, tv = BOUNDS[suite]
    return (s["finished"] and all(a <= b for a, b in zip(s["steady_state_max_abs_e"], e))
            and max(s["steady_state_peak_abs_tau"]) <= peak and max(s["tau_variation"]) <= tv
            and (s["steady_state_saturated_fraction"] or 0.0) == 0.0)


def report_section(summaries: dict[tuple[str, str], dict]) -> list[str]:
    """Markdown: one row per (example, suite), the suite's bounds beside the measured figures."""
    L = ["## Real sensors", "",
         "The smooth default with the float32 C controller in the loop, behind the firmware's EKF (`--estimator ekf`),",
         "on the packaged suites (docs/DECISIONS.md, sections 12-13). The bounds are the ideal, lab and field rows, per suite (docs/DECISIONS.md, 'Sensors in the loop').", "",
         "| example | sensors | ss max abs e (m) | ss peak abs tau (N m) | tau variation (N m / sample) | ss share at the limit "
         "| estimator RMS position (m) | bounds met |",
         "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for (ex, suite), s in summaries.items():
        e, peak, tv = BOUNDS[suite]
        rms = s.get("estimator_rms_position_error")
        goal = ESTIMATOR_GOAL.get(suite)
        L.append(f"| {ex} | {suite} | {_fmt(s['steady_state_max_abs_e'])} (<= {_fmt(e)}) | {_fmt(s['steady_state_peak_abs_tau'])} "
                 f"(<= {peak:g}) | {_fmt(s['tau_variation'])} (<= {tv:g}) | {_fmt(s['steady_state_saturated_fraction'])} (= 0) "
                 f"| {_fmt(rms)}{f' (<= {goal:g})' if goal else ''} | {'yes' if meets(suite, s) else 'no'} |")
    missed = sorted({suite for (_, suite), s in summaries.items() if not meets(suite, s)})
    if not missed:
        L += ["", "Every row meets its suite's bounds.", ""]
    else:
        # What the measurements say about each suite that misses.
        why = {"field": "the field suite's fixes (1 cm of noise at 20 Hz, 50 ms late) leave the estimate's position about "
                        "1 cm RMS off, the size of the examples' bound: the position, not the heading, is what "
                        "misses (docs/DECISIONS.md, 'The field estimator: the slip's rate')",
               "lab": "the lab row is met in the measurements of docs/DECISIONS.md, 'Gains for real sensors'; "
                      "a miss here is a regression"}
        default = "see docs/DECISIONS.md, 'Gains for real sensors'"
        L += [""] + [f"Not met on {suite} sensors: {why.get(suite, default)}." for suite in missed] + [""]
    return L
