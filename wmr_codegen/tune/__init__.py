"""Tuning as a command (`wmr-codegen tune`): a controller for this robot and these sensors, with a certificate.

space.py says what is searched and over which ranges (in the robot's units), bounds.py what a run
must meet and its margins, problem.py the robustness set as sweep specs and one trial's score through
the sweep machinery, search.py the Optuna study (seeded, resumable), certificate.py and report.py the
fresh sweep of the tuned file and report.md, run.py all of it in order.
"""
from __future__ import annotations

from wmr_codegen.tune.run import Request, tune

__all__ = ["Request", "tune"]
