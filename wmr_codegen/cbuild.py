"""Compile the exported C controller and call it from Python through ctypes.

Used by the equivalence tests, the benchmark and the software-in-the-loop
runner. The loaded library reports sizeof(wmr_real); loading checks it against
the precision asked for, because a float build called as double (or through
casadi.external, which does not check) returns garbage without complaint.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from importlib import resources
from pathlib import Path

import numpy as np

from wmr_codegen.cfiles import SOURCES

# -ffp-contract=off: no fused multiply-add, so the host builds (SIL) and the Cortex-M4F (PIL, which
# has vfma) round alike. GCC's -std=c99 already implies it; clang's default is "on" in every mode.
STRICT_FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic", "-ffp-contract=off"]
FLOAT_FLAGS = ["-DWMR_USE_FLOAT", "-Wdouble-promotion", "-Wfloat-conversion"]
_REAL = {"double": (ctypes.c_double, 8), "float": (ctypes.c_float, 4)}


class CompileError(RuntimeError):
    pass


def find_compiler() -> str | None:
    """$CC if set, else cc, gcc or clang on PATH; None if there is none."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    for name in ("cc", "gcc", "clang"):
        if shutil.which(name):
            return shutil.which(name)
    return None


def compiler() -> str:
    """The C compiler of find_compiler(), or CompileError."""
    cc = find_compiler()
    if cc is None:
        raise CompileError("no C compiler (cc, gcc or clang, or $CC) on PATH")
    return cc


def compile_shared(c_dir: Path, precision: str, out_dir: Path | None = None) -> Path:
    """Build the controller API and kernel of one precision into a shared library.

    The library name carries a hash of the sources, so a changed export never
    reuses a stale build.
    """
    c_dir = Path(c_dir)
    # The SIL adapter puts the controller behind the loop's controller port (loop.port).
    adapter = Path(str(resources.files("wmr_codegen").joinpath("templates", "sil_adapter.c")))
    sources = [c_dir / "wmr_controller.c", c_dir / SOURCES[precision], adapter]
    return shared_library("wmr_controller", c_dir, sources, [c_dir / "wmr_controller.h"], precision, out_dir)


def shared_library(name: str, c_dir: Path, sources: list[Path], headers: list[Path], precision: str,
                   out_dir: Path | None = None) -> Path:
    """lib{name}_{precision}_{hash}.so from `sources` with the strict flags (and FLOAT_FLAGS for float).

    The name carries a hash of the sources, the headers, the compiler and the flags: a changed
    export or a changed build is never a stale hit. Built under a temporary name and renamed,
    so that a concurrent build never loads half a file.
    """
    flags = STRICT_FLAGS + (FLOAT_FLAGS if precision == "float" else [])
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in [*sources, *headers])
                            + " ".join([compiler(), *flags]).encode())
    out_dir = Path(out_dir) if out_dir else Path(tempfile.gettempdir()) / "wmr-codegen-builds"
    out_dir.mkdir(parents=True, exist_ok=True)
    lib = out_dir / f"lib{name}_{precision}_{digest.hexdigest()[:16]}.so"
    if lib.exists():
        return lib
    tmp = lib.with_suffix(f".tmp{np.random.default_rng().integers(1 << 30)}.so")
    cmd = [compiler(), *flags, "-shared", "-fPIC", "-I", str(c_dir), "-o", str(tmp), *map(str, sources), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise CompileError(f"{' '.join(cmd)}\n{proc.stderr}")
    tmp.replace(lib)
    return lib


class CController:
    """The compiled wmr_controller API, one state struct per instance."""

    def __init__(self, lib_path: Path, precision: str, n_mem: int, n_diag: int):
        real, size = _REAL[precision]
        self.lib = ctypes.CDLL(str(lib_path))
        self.lib.wmr_controller_real_size.restype = ctypes.c_int
        got = self.lib.wmr_controller_real_size()
        if got != size:
            raise CompileError(f"{lib_path} was built with sizeof(wmr_real) = {got}, expected {size} ({precision})")
        self.real, self.precision, self.n_mem, self.n_diag = real, precision, n_mem, n_diag
        self.lib.wmr_controller_inputs_hash.restype = ctypes.c_char_p
        # The state struct is opaque here: allocate generously and let C own its layout.
        self._state = ctypes.create_string_buffer(1 << 16)
        self._tau = (real * 2)()
        self._diag = (real * n_diag)()
        self._meas = (real * 5)()
        self._ref = (real * 4)()
        step = self.lib.wmr_controller_step_diag
        step.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, real, ctypes.c_void_p, ctypes.c_void_p]
        step.restype = ctypes.c_int
        self._step = step
        self.reset()

    def reset(self) -> None:
        self.lib.wmr_controller_init(self._state)

    @property
    def inputs_hash(self) -> str:
        return self.lib.wmr_controller_inputs_hash().decode()

    def mem(self) -> np.ndarray:
        """The controller memory (the first member of the state struct)."""
        arr = (self.real * self.n_mem).from_buffer(self._state)
        return np.array(arr[:], dtype=float)

    def set_mem(self, mem: np.ndarray) -> None:
        arr = (self.real * self.n_mem).from_buffer(self._state)
        arr[:] = [float(x) for x in mem]

    def port(self) -> tuple[int, int]:
        """(address of wmr_sil_controller, address of the state): the controller behind the loop's port."""
        return ctypes.cast(self.lib.wmr_sil_controller, ctypes.c_void_p).value, ctypes.addressof(self._state)

    def step(self, meas, ref, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """One sample: returns (tau, diag) and advances the memory."""
        self._meas[:] = [float(x) for x in meas]
        self._ref[:] = [float(x) for x in ref]
        status = self._step(self._state, self._meas, self._ref, dt, self._tau, self._diag)
        if status != 0:
            raise RuntimeError(f"wmr_controller_step returned {status}")
        return np.array(self._tau[:], dtype=float), np.array(self._diag[:], dtype=float)


def load_controller(c_dir: Path, precision: str, n_mem: int, n_diag: int, build_dir: Path | None = None) -> CController:
    """Compile (if needed) and load the exported controller of one precision."""
    return CController(compile_shared(c_dir, precision, build_dir), precision, n_mem, n_diag)
