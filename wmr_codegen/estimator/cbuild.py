"""Compile the exported C estimator (estimator.cexport) and call it through ctypes.

Used by the proof tests and the software-in-the-loop run of the raw cut. The library is
built with the strict flags of the controller's (cbuild.STRICT_FLAGS, and FLOAT_FLAGS for
float32) and named by a hash of its sources, as cbuild does for the controller.
"""
from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from wmr_codegen.cbuild import shared_library
from wmr_codegen.cfiles import ESTIMATOR_SOURCES
from wmr_codegen.estimator.firmware import PARAMS

N_PARAMS = len(PARAMS)  # wmr_est_params, in order

_REAL = {"double": ctypes.c_double, "float": ctypes.c_float}


def state_bytes(n_state: int) -> int:
    """More than any wmr_estimator_state of n_state reals (C owns the layout): the state and its
    copy, the update and the kernels' work vectors are each at most a few n_state reals."""
    return max(1 << 15, 8 * (4 * n_state + 4096))


def compile_estimator(c_dir: Path, precision: str, out_dir: Path | None = None, extra: tuple[Path, ...] = ()) -> Path:
    """A shared library of the estimator API and kernel of one precision (plus `extra` sources)."""
    c_dir = Path(c_dir)
    sources = [c_dir / "wmr_estimator.c", c_dir / ESTIMATOR_SOURCES[precision], *map(Path, extra)]
    return shared_library("wmr_estimator", c_dir, sources, [c_dir / "wmr_estimator.h", c_dir / "wmr_controller.h"], precision, out_dir)


def frame_type(precision: str) -> type[ctypes.Structure]:
    real = _REAL[precision]
    fields = [(n, real) for n in ("enc_R", "enc_L", "gyro", "fix_x", "fix_y", "fix_theta")] + [("fix_valid", ctypes.c_int)]
    return type(f"wmr_est_frame_{precision}", (ctypes.Structure,), {"_fields_": fields})


def report_type(precision: str) -> type[ctypes.Structure]:
    real = _REAL[precision]
    fields = [("innovation", real * 3), ("nis", real), ("decision", ctypes.c_int), ("rejections", ctypes.c_int)]
    return type(f"wmr_est_fix_report_{precision}", (ctypes.Structure,), {"_fields_": fields})


class CEstimator:
    """The compiled wmr_estimator API, one state struct per instance."""

    def __init__(self, lib_path: Path, precision: str, n_state: int):
        self.real, self.precision, self.n_state = _REAL[precision], precision, n_state
        self.lib = ctypes.CDLL(str(lib_path))
        self._state = ctypes.create_string_buffer(state_bytes(n_state))
        self.Frame = frame_type(precision)
        self._frame, self._meas, self._pose, self._params = self.Frame(), (self.real * 5)(), (self.real * 3)(), (self.real * N_PARAMS)()
        self.lib.wmr_estimator_init.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self.lib.wmr_estimator_init.restype = ctypes.c_int
        self.lib.wmr_estimator_step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, self.real, ctypes.c_void_p]
        self.lib.wmr_estimator_step.restype = ctypes.c_int
        self.lib.wmr_estimator_inputs_hash.restype = ctypes.c_char_p
        self.lib.wmr_estimator_state_vector.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        self.lib.wmr_estimator_state_vector.restype = ctypes.c_int
        self._report = report_type(precision)()
        self.lib.wmr_estimator_fix_report.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        self.lib.wmr_estimator_fix_report.restype = ctypes.c_int

    def init(self, pose, params) -> int:
        self._pose[:] = [float(v) for v in pose]
        self._params[:] = [float(v) for v in params]
        return self.lib.wmr_estimator_init(self._state, self._pose, self._params)

    def state(self) -> np.ndarray:
        """The firmware state in the definition's order (estimator.firmware: the core, then each
        ring newest first), from wmr_estimator_state_vector, in double."""
        out = (self.real * self.n_state)()
        if self.lib.wmr_estimator_state_vector(self._state, out) != 0:
            raise RuntimeError("wmr_estimator_state_vector refused the state")
        return np.array(out[:], dtype=float)

    def set_state(self, x, latency: int, n_core: int) -> None:
        """Set the state from the definition's order: the rings laid out with their head at slot 0
        (the oldest entry in slot 0, the newest in slot L - 1)."""
        x = [float(v) for v in x]
        raw = list(x[:n_core])
        for ring in range(2):
            entries = [x[n_core + 3 * (ring * latency + j) : n_core + 3 * (ring * latency + j) + 3] for j in range(latency)]
            raw += [v for e in reversed(entries) for v in e]
        (self.real * self.n_state).from_buffer(self._state)[:] = raw
        ctypes.c_int.from_buffer(self._state, ctypes.sizeof(self.real) * self.n_state).value = 0

    def kept_bytes(self) -> bytes:
        """The bytes that a refused step must leave as they were: x, the rings' head, the params."""
        r = ctypes.sizeof(self.real)
        params_at = -(-(self.n_state * r + ctypes.sizeof(ctypes.c_int)) // r) * r
        return bytes(self._state.raw[: params_at + N_PARAMS * r])

    def fix_report(self) -> tuple[np.ndarray, float, int, int]:
        """The last step's fix (wmr_estimator_fix_report): innovation (3), NIS, decision
        (estimator.firmware.DECISION's codes) and the consecutive rejections after it."""
        r = self._report
        if self.lib.wmr_estimator_fix_report(self._state, ctypes.byref(r)) != 0:
            raise RuntimeError("wmr_estimator_fix_report refused its arguments")
        return np.array(r.innovation[:], dtype=float), float(r.nis), int(r.decision), int(r.rejections)

    def raw_state(self) -> bytes:
        return bytes(self._state.raw)

    def step(self, frame, dt: float, valid: int | None = None) -> tuple[int, np.ndarray]:
        """frame: the 7 values of estimator.firmware.FRAME (the flag as int(frame[6]) unless `valid`)."""
        f = self._frame
        f.enc_R, f.enc_L, f.gyro, f.fix_x, f.fix_y, f.fix_theta = (float(v) for v in frame[:6])
        f.fix_valid = int(frame[6]) if valid is None else int(valid)
        status = self.lib.wmr_estimator_step(self._state, ctypes.byref(f), dt, self._meas)
        return status, np.array(self._meas[:], dtype=float)


def load_estimator(c_dir: Path, precision: str, n_state: int, build_dir: Path | None = None) -> CEstimator:
    return CEstimator(compile_estimator(c_dir, precision, build_dir), precision, n_state)


class CFirmwarePair:
    """The exported estimator and controller in one library, behind the port's raw cut (SIL)."""

    def __init__(self, c_dir: Path, precision: str, build_dir: Path | None = None):
        from importlib import resources

        from wmr_codegen.cfiles import SOURCES

        c_dir = Path(c_dir)
        adapter = Path(str(resources.files("wmr_codegen").joinpath("templates", "sil_adapter_raw.c")))
        path = compile_estimator(c_dir, precision, build_dir, extra=(c_dir / "wmr_controller.c", c_dir / SOURCES[precision], adapter))
        self.lib = ctypes.CDLL(str(path))
        self.lib.wmr_sil_pair_size.restype = ctypes.c_int
        self._state = ctypes.create_string_buffer(self.lib.wmr_sil_pair_size())
        self.lib.wmr_sil_pair_init.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self.lib.wmr_sil_pair_init.restype = ctypes.c_int

    def init(self, pose0, params) -> None:
        pose = (ctypes.c_double * 3)(*map(float, pose0))
        p = (ctypes.c_double * N_PARAMS)(*map(float, params))
        status = self.lib.wmr_sil_pair_init(self._state, pose, p)
        if status != 0:
            raise RuntimeError(f"wmr_estimator_init returned {status}")

    def port(self) -> tuple[int, int]:
        """(address of wmr_sil_raw, address of the pair's state): the firmware behind the port's raw cut."""
        return ctypes.cast(self.lib.wmr_sil_raw, ctypes.c_void_p).value, ctypes.addressof(self._state)
