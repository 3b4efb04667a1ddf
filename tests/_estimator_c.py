"""The emitted estimator functions as single-precision C, for a test (not the product's export).

CasADi's code generator with casadi_real = float, made single precision throughout by
cexport.to_single_precision (the controller's float kernel does the same), compiled with
-ffp-contract=off and called through ctypes on preallocated float32 buffers.
"""
from __future__ import annotations

import ctypes
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np

from wmr_codegen.cexport import to_single_precision


class FloatKernel:
    """One compiled float function: call(*inputs) -> list of float32 outputs (column-major)."""

    def __init__(self, lib: ctypes.CDLL, f: ca.Function) -> None:
        self.fn = getattr(lib, f.name())
        self.fn.restype = ctypes.c_int
        fp = ctypes.POINTER(ctypes.c_float)
        self.args = [np.zeros(f.nnz_in(i), np.float32) for i in range(f.n_in())]
        self.res = [np.zeros(f.nnz_out(i), np.float32) for i in range(f.n_out())]
        sz_arg, sz_res, sz_iw, sz_w = f.sz_arg(), f.sz_res(), f.sz_iw(), f.sz_w()
        self.arg_p = (fp * sz_arg)(*[a.ctypes.data_as(fp) for a in self.args], *([None] * (sz_arg - len(self.args))))
        self.res_p = (fp * sz_res)(*[r.ctypes.data_as(fp) for r in self.res], *([None] * (sz_res - len(self.res))))
        self.iw = (ctypes.c_int * max(sz_iw, 1))()
        self.w = np.zeros(max(sz_w, 1), np.float32)
        self.w_p = self.w.ctypes.data_as(fp)
        self.shapes = [f.size_out(i) for i in range(f.n_out())]

    def __call__(self, *inputs) -> list[np.ndarray]:
        for buf, x in zip(self.args, inputs, strict=True):
            buf[:] = np.ravel(np.asarray(x, dtype=np.float32), order="F")
        if self.fn(self.arg_p, self.res_p, self.iw, self.w_p, 0) != 0:
            raise RuntimeError("kernel failed")
        return [r.copy() if s[1] == 1 else r.reshape(s, order="F").copy() for r, s in zip(self.res, self.shapes)]


def compile_float(functions: list[ca.Function], workdir: Path, cc: str) -> dict[str, FloatKernel]:
    opts = {"with_header": False, "casadi_int": "int", "with_export": False, "casadi_real": "float"}
    cg = ca.CodeGenerator("ekf_float", opts)
    for f in functions:
        cg.add(f)
    src = workdir / "ekf_float.c"
    src.write_text(to_single_precision(cg.dump()))
    lib = workdir / "libekf_float.so"
    subprocess.run([cc, "-O2", "-std=c99", "-fPIC", "-shared", "-ffp-contract=off", "-o", str(lib), str(src), "-lm"], check=True)
    dll = ctypes.CDLL(str(lib))
    return {f.name(): FloatKernel(dll, f) for f in functions}
