"""`simulate --controller-impl c|c-float`: the exported C of this very controller in the loop.

The C is exported from the controller already built (no second SymPy
derivation) into a scratch directory $TMPDIR/wmr-sil-XXXX, compiled and run
against the CasADi plant. The scratch directory is removed when the run ends,
whether it succeeds, fails or is interrupted.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

from wmr_codegen.controller.core import Controller
from wmr_codegen.model import Model
from wmr_codegen.sim.runner import Progress, SimResult, simulate_sampled, simulate_sil
from wmr_codegen.sim.scenario import Scenario

SCRATCH_PREFIX = "wmr-sil-"


def simulate_exported_c(
    model: Model, controller: Controller, scenario: Scenario, precision: str,
    rate: float = 1000.0, progress: Progress | None = None,
) -> SimResult:
    """Run the compiled C controller (double or float) and record its largest state
    difference from the CasADi run of the same loop in meta."""
    from wmr_codegen.cexport import c_banner_lines, render_c
    from wmr_codegen.generate import inputs_hash, tool_versions

    config = controller.config
    with tempfile.TemporaryDirectory(prefix=SCRATCH_PREFIX) as scratch:
        tmp = Path(scratch)
        digest = inputs_hash(model.params, {"config": config.to_dict()})
        for rel, data in render_c(controller, c_banner_lines(tool_versions(), digest, config.law), digest).items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp / rel).write_bytes(data)
        res = simulate_sil(model, controller, scenario, tmp / "c", precision, rate=rate, progress=progress)
    ref = simulate_sampled(model, controller, scenario, rate=rate)
    n = min(ref.x.shape[1], res.x.shape[1])
    diff = float(abs(ref.x[:, :n] - res.x[:, :n]).max()) if n else float("nan")
    res.meta["max_abs_state_diff_vs_casadi"] = diff
    return res
