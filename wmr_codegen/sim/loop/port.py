"""The SIL and PIL executor: the loop's stages compiled around a controller port.

The stages ahead of the controller (sensors) and behind it (clip, true error,
plant) are those of the loop definition (`controller_port`),
emitted as scalar C (loop.lanes_c) into a library cached like the lane
library. Its driver (templates/sil_driver.c) calls the controller through a
function pointer each sample: the exported C controller's own adapter
(templates/sil_adapter.c, built by cbuild), so that a SIL run costs
milliseconds, or a host callback for a controller that lives elsewhere (the
PIL target), which may be as slow as its link.
"""
from __future__ import annotations

import ctypes
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from wmr_codegen.controller.core import N_DIAG
from wmr_codegen.sim.loop import lanes_c, library
from wmr_codegen.sim.loop.definition import LoopDefinition

_DP = ctypes.POINTER(ctypes.c_double)
PORT = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, _DP, _DP, ctypes.c_double, _DP, _DP, _DP, _DP)
CALLBACK_FAILED = 99  # the status a host callback returns when it raised
# What the controller's nonzero status means (generated/c/wmr_controller.h, WMR_ERR_*).
REFUSALS = {1: "WMR_ERR_INPUT: a non-finite measurement, reference or dt", 2: "WMR_ERR_OUTPUT: its torque or memory would not be finite",
            3: "WMR_ERR_KERNEL: the kernel failed"}


class StepRefused(RuntimeError):
    """The controller behind the port refused a step with a WMR_ERR_* status: the run stops there
    (a Stepper raises it; the C controller's status is turned into it)."""

    def __init__(self, status: int, where: str = "the controller") -> None:
        self.status = int(status)
        super().__init__(f"{where} refused the step ({REFUSALS.get(self.status, f'status {self.status}')})")


@dataclass
class Refusal:
    """A run the controller stopped: how many samples were recorded before it, and why."""

    samples: int
    status: int
    reason: str


class Stepper(Protocol):
    """A controller behind the port from Python: the PIL target, or anything with these two.

    step gets what the port delivers (meas, or the raw frame with cut "raw") and returns
    (tau, diag), or (tau, diag, meas) when it ran a firmware: the measurement its controller saw.
    """

    def mem(self) -> np.ndarray: ...

    def step(self, meas: np.ndarray, ref: np.ndarray, dt: float) -> tuple[np.ndarray, ...]: ...


N_IN = {"meas": 5, "raw": 7}  # what the controller port receives: meas, or the raw frame (estimator.firmware.FRAME)


def render_c(defn: LoopDefinition, title: str, vmath: str = "libm", width: int = 4, cut: str = "meas") -> tuple[str, dict]:
    from wmr_codegen.cexport import render_template
    from wmr_codegen.provenance import tool_versions

    before, after = defn.controller_port(cut)
    lay = defn.layout
    n_sens = before.nnz_in(1)
    text = render_template(
        "sil_driver.c", version=tool_versions()["wmr-codegen"], title=title, prelude=lanes_c.prelude(1, vmath, width), n_x=lay.n_x,
        n_in=N_IN[cut], n_mem=lay.n_mem, n_sens=n_sens, n_w=lay.n_w,
        n_theta=lay.n_theta, n_noise=lay.n_noise, n_diag=N_DIAG, n_y=lay.n_y, n_frame=before.nnz_out(2),
        before=lanes_c.emit_function(before, "wmr_cl_before", 1, shared=frozenset({3}), vmath=vmath).code,
        after=lanes_c.emit_function(after, "wmr_cl_after", 1, shared=frozenset({4}), vmath=vmath).code,
    )
    return text, {"layout": lay.to_dict(), "mem0": defn.controller.mem0.tolist(), "cut": cut, "n_in": N_IN[cut]}


class PortLibrary:
    """`wmr_sil_run` of a compiled stages library."""

    def __init__(self, path, n_y: int, n_mem: int, n_in: int = 5):
        self.path, self.n_y, self.n_mem, self.n_in = path, n_y, n_mem, n_in
        self._lib = ctypes.CDLL(str(path))
        self._run = self._lib.wmr_sil_run
        self._run.restype = ctypes.c_long
        self._run.argtypes = [ctypes.c_long, ctypes.c_double, *[ctypes.c_void_p] * 8]

    def run(self, theta: np.ndarray, x0: np.ndarray, sens0: np.ndarray, n: int, dt: float, controller, ref: np.ndarray,
            noise: np.ndarray | None = None, progress: Callable[[float], None] | None = None) -> tuple[np.ndarray, Refusal | None]:
        """(y (n_y, n'), refusal) of one run; n' < n if the state stopped being finite, or if the
        controller refused a step (refusal then says which sample and why; else None).

        ref: the reference stream (n, 4) the controller tracks (Scenario.reference_stream).

        controller: an object with port() -> (function address, user pointer) (the
        C controller, cbuild.CController), or a Stepper called back from C, which may raise
        StepRefused.
        noise: the sensor draws (n, n_noise), scaled by theta's standard deviations.
        """
        th = np.ascontiguousarray(theta, dtype=float)
        x = np.ascontiguousarray(x0, dtype=float)
        s0 = np.ascontiguousarray(np.r_[sens0, 0.0], dtype=float)  # never empty
        nz = None if noise is None else np.ascontiguousarray(noise, dtype=float)
        rf = library.reference_buffer(ref, n)
        y = np.full((n, self.n_y), np.nan)  # a row is written once its controller step succeeded
        errors: list[BaseException] = []
        if hasattr(controller, "port"):
            fn, user, keep = *controller.port(), None
        else:
            keep = PORT(_callback(controller, self.n_mem, self.n_in, n, progress, errors))
            fn, user = ctypes.cast(keep, ctypes.c_void_p), None
        got = self._run(n, dt, th.ctypes.data, x.ctypes.data, s0.ctypes.data, None if nz is None else nz.ctypes.data,
                        rf.ctypes.data, fn, user, y.ctypes.data)
        refused = [e for e in errors if isinstance(e, StepRefused)]
        if errors and not refused:
            raise errors[0]
        if got < 0:
            k = int(np.argmax(np.isnan(y[:, 0]))) if np.isnan(y[:, 0]).any() else n  # x_M is finite in every row written
            reason = str(refused[0]) if refused else str(StepRefused(-got, "the C controller"))
            return y[:k].T, Refusal(k, refused[0].status if refused else int(-got), reason)
        return y[:got].T, None


def _callback(stepper: Stepper, n_mem: int, n_in: int, n: int, progress, errors: list) -> Callable:
    count = [0]

    def call(_user, inp, ref, dt, tau, diag, mem, seen) -> int:
        try:
            m = stepper.mem()
            for i in range(n_mem):
                mem[i] = float(m[i])
            got = np.ctypeslib.as_array(inp, (n_in,)).copy()
            out = stepper.step(got, np.ctypeslib.as_array(ref, (4,)).copy(), dt)
            t, d = out[0], out[1]
            s = out[2] if len(out) > 2 else got[:5]
            tau[0], tau[1] = float(t[0]), float(t[1])
            for i in range(N_DIAG):
                diag[i] = float(d[i])
            for i in range(5):
                seen[i] = float(s[i])
            if progress and count[0] % 1000 == 0:
                progress(count[0] / n)
            count[0] += 1
            return 0
        except StepRefused as exc:  # the run stops here, with what it recorded
            errors.append(exc)
            return exc.status
        except BaseException as exc:  # noqa: BLE001 (re-raised after the C driver returns)
            errors.append(exc)
            return CALLBACK_FAILED

    return call


def port_library(inputs: dict, cc: str, definition: Callable[[], LoopDefinition], title: str, cut: str = "meas") -> PortLibrary:
    """The cached stages library for the loop's inputs, or a new one built from definition().

    cut: where the stages stop (LoopDefinition.controller_port): "meas" or "raw".
    """
    inputs = {**inputs, "variant": "controller port", "lanes": 1, **({"cut": cut} if cut != "meas" else {})}
    entry = library.lookup(inputs) or library.build(
        inputs, cc, lambda: render_c(definition(), title, inputs["vmath"], inputs["vmath_width"], cut))
    lay = entry.meta["layout"]
    return PortLibrary(entry.library, lay["n_y"], lay["n_mem"], N_IN[cut])
