"""The executors of the one loop definition (loop.definition).

- `SXExecutor`: CasADi's SX virtual machine, `sample` under `mapaccum` (no compiler needed);
- `compiled_entry`: the lane library of `sample` (loop.lanes_c, templates/loop_driver.c),
  from the input-keyed cache (loop.library) or built into it;
- `loop.port`: the stages around the controller compiled, with another controller in
  the controller's place: the exported C (SIL) or the target over the PIL link.

All of them take the same run-time inputs (theta, the initial lane state, the
sensor draws, the reference stream) and give the same y layout, so a result does not depend on the
executor beyond rounding; the tests state the bounds.
"""
from __future__ import annotations

import json
from collections.abc import Callable

import casadi as ca
import numpy as np

from wmr_codegen.controller.config import ControllerConfig
from wmr_codegen.estimator.settings import SETTINGS as ESTIMATOR_SETTINGS
from wmr_codegen.sim.loop import lanes_c, library
from wmr_codegen.sim.loop.definition import N_REF, LoopDefinition
from wmr_codegen.model import Model
from wmr_codegen.sim.scenario import Scenario


def key_inputs(model: Model, config: ControllerConfig, scenario: Scenario, rate: float, substeps: int,
               lanes: int, isa: str, cc: str, vmath: str = "libm", sensors=None, vmath_width: int | None = None,
               firmware: str = "hold") -> dict:
    """Everything the compiled loop is a function of (the cache key), without building a graph."""
    from wmr_codegen.sim.plant import MODULE
    import hashlib
    from pathlib import Path

    source = (Path(model.source) / MODULE).read_bytes()
    return {
        "code": library.code_fingerprint(),
        "model_source_sha256": hashlib.sha256(source).hexdigest(),
        "model_params": {k: float(v) for k, v in sorted(model.params.items())},
        # The estimator's settings are run-time inputs (theta), not part of what is compiled.
        "config": json.loads(json.dumps({k: v for k, v in config.to_dict().items() if k not in ESTIMATOR_SETTINGS},
                                        sort_keys=True)),
        # The slips as the loop compiles them in (their serialized SX: a subclass that writes its own
        # cannot alias another's); the target is a run-time input, the reference stream.
        "signals": {"slip_sx_sha256": scenario.slip_digest(), "target": "reference stream"},
        "rate": float(rate), "substeps": int(substeps), "lanes": int(lanes), "isa": isa,
        "sensors": {"kind": "ideal"} if sensors is None or sensors.ideal else
        {**sensors.structure(), "latency_samples": sensors.latency_samples(rate), "firmware": firmware,
         "estimator_sha256": _estimator_digest(model) if firmware in ("ekf", "cv") else None},
        "vmath": vmath, "vmath_width": int(lanes if vmath_width is None else vmath_width), "casadi": ca.__version__, "compiler": library.compiler_identity(cc),
        "flags": library.flags(lanes, isa, vmath), "libs": ["-lmvec", "-lm"] if vmath == "libmvec" else ["-lm"],
    }


def _estimator_digest(model: Model) -> str:
    import hashlib
    from pathlib import Path

    from wmr_codegen.estimator.functions import MODULE

    return hashlib.sha256((Path(model.source) / MODULE).read_bytes()).hexdigest()


def render_c(defn: LoopDefinition, lanes: int, title: str, vmath: str = "libm", width: int = 8) -> tuple[str, dict]:
    """The lane library's C and the sidecar facts an executor needs without the graph."""
    from wmr_codegen.cexport import render_template
    from wmr_codegen.provenance import tool_versions

    lay = defn.layout
    sample = lanes_c.emit_function(defn.sample, "wmr_cl_sample", lanes, shared=frozenset({1, 2}), vmath=vmath)
    derived = lanes_c.emit_function(defn.derived, "wmr_cl_derived", lanes, vmath=vmath)
    text = render_template(
        "loop_driver.c", version=tool_versions()["wmr-codegen"], title=title, lanes=lanes, prelude=lanes_c.prelude(lanes, vmath, width),
        n_s=lay.n_s, n_theta=lay.n_theta, n_q=lay.n_q, n_noise=lay.n_noise, n_ref=N_REF, n_y=lay.n_y, derived=derived.code,
        sample=sample.code,
    )
    facts = {"layout": lay.to_dict(), "mem0": defn.controller.mem0.tolist(),
             "instructions": {"per_lane": sample.n_lane, "shared": sample.n_shared}}
    return text, facts


def compiled_entry(inputs: dict, cc: str, definition: Callable[[], LoopDefinition], title: str) -> library.Entry:
    """The cached library for `inputs`, or a new one built from definition() (called only on a miss)."""
    entry = library.lookup(inputs)
    if entry is None:
        entry = library.build(inputs, cc, lambda: render_c(definition(), inputs["lanes"], title, inputs["vmath"], inputs["vmath_width"]))
    return entry


class SXExecutor:
    """`sample` in CasADi's virtual machine: one mapaccum over the horizon per run."""

    def __init__(self, defn: LoopDefinition):
        self.defn = defn
        self._horizons: dict[int, ca.Function] = {}

    def run(self, theta: np.ndarray, state: np.ndarray, n: int, ref: np.ndarray, noise: np.ndarray | library.Draws | None = None,
            record: bool = False, threads: int = 1) -> tuple[np.ndarray, np.ndarray | None]:
        """The LaneLibrary.run contract, run by run."""
        if n not in self._horizons:
            self._horizons[n] = self.defn.sample.mapaccum(n)
        F, lay = self._horizons[n], self.defn.layout
        K = ca.DM(np.arange(n, dtype=float)).T
        REF = ca.DM(library.reference_buffer(ref, n).T)
        R = theta.shape[1]
        out_s, out_y = np.empty_like(state, dtype=float), (np.empty((n, lay.n_y, R)) if record else None)
        for r in range(R):
            q = self.defn.derived(theta[:, r])
            if noise is None:
                nz = np.zeros((lay.n_noise, n))
            elif callable(noise):
                nz = np.empty((n, lay.n_noise))
                noise(r, nz)
                nz = nz.T
            else:
                nz = noise[r].T
            S, Y = F(state[:, r], K, REF, nz, theta[:, r], q)
            out_s[:, r] = np.array(S[:, -1]).ravel() if n else state[:, r]
            if record:
                out_y[:, :, r] = np.array(Y).T
        return out_s, out_y
