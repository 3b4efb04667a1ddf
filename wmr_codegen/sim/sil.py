"""Software in the loop for any configuration: export its C to a scratch folder, run, clean up.

The C must be the export of the very controller being simulated, so it is
rendered from the CasADi functions already built (no SymPy derivation at run
time) into a temporary directory that is removed afterwards, failed runs included.
"""
from __future__ import annotations

import tempfile
from pathlib import Path

from wmr_codegen.cexport import export_c as write_export
from wmr_codegen.controller.core import Controller
from wmr_codegen.model import Model
from wmr_codegen.sim.runner import Progress, SimResult, simulate_sampled, simulate_sil
from wmr_codegen.sim.scenario import Scenario

PRECISION = {"c": "double", "c-float": "float"}


def export_c(controller: Controller, model: Model, out_dir: Path) -> Path:
    """Write the C export of `controller` under out_dir/c and return that folder."""
    return write_export(controller, model.params, out_dir)


def simulate_c(
    model: Model,
    controller: Controller,
    scenario: Scenario,
    impl: str = "c-float",
    rate: float = 1000.0,
    progress: Progress | None = None,
    compare: bool = True,
    sensors=None,
    seed: int = 0,
    firmware: str = "ekf",
    slip_scale: float = 1.0,
) -> SimResult:
    """The sampled closed loop with the exported C of `controller` (impl "c" or "c-float").

    slip_scale multiplies the slips of (31), in the C run and in the CasADi run it is compared with.

    With compare, meta gains max_abs_state_diff_vs_casadi, the largest state
    difference from the CasADi double run of the same loop (on the same sensor draws).
    """
    with tempfile.TemporaryDirectory(prefix="wmr-sil-") as tmp:
        c_dir = export_c(controller, model, Path(tmp))
        res = simulate_sil(model, controller, scenario, c_dir, PRECISION[impl], rate=rate, progress=progress,
                           sensors=sensors, seed=seed, firmware=firmware, slip_scale=slip_scale)
    if compare:
        from wmr_codegen.sim.compiled import RunInputs, run_one

        if sensors is None or sensors.ideal:
            ref = simulate_sampled(model, controller, scenario, rate=rate, slip_scale=slip_scale)
        else:  # the CasADi double loop on the same sensor draws
            ref = run_one(model, controller, scenario, RunInputs(seed=seed, slip_scale=float(slip_scale)), rate=rate, sensors=sensors, firmware=firmware).result
        n = min(ref.x.shape[1], res.x.shape[1])
        res.meta["max_abs_state_diff_vs_casadi"] = float(abs(ref.x[:, :n] - res.x[:, :n]).max())
        pos = abs(ref.x[:2, :n] - res.x[:2, :n]).max() if n else 0.0
        res.meta["max_abs_position_diff_vs_casadi"] = float(pos)
    return res
