"""Load generated/estimator_functions.py: the EKFs of derive/estimator.py as CasADi functions.

Loading needs CasADi only and never executes the file (see reader.py).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from wmr_codegen.errors import InputError
from wmr_codegen.estimator.reader import read_builder
from wmr_codegen.fsutil import read_generate_manifest
from wmr_codegen.model import packaged_generated_dir

MODULE = "estimator_functions.py"
# The functions and their signatures (inputs, outputs) the API relies on.
SIGNATURES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "ekf_model": (("xi", "u", "q_params", "dt"), ("xi_next", "F", "G", "Q")),
    "ekf_predict": (("xi", "P", "u", "q_params", "dt"), ("xi_next", "P_next")),
    "ekf_update_pos": (("xi", "P", "z", "R"), ("xi_next", "P_next", "innovation", "S")),
    "ekf_update_pose": (("xi", "P", "z", "R"), ("xi_next", "P_next", "innovation", "S")),
    "cv_model": (("xi", "q_params", "dt"), ("xi_next", "F", "Q")),
    "cv_predict": (("xi", "P", "q_params", "dt"), ("xi_next", "P_next")),
    "cv_twist": (("u", "noise", "dt"), ("z", "R")),
    "cv_update_twist": (("xi", "P", "z", "R"), ("xi_next", "P_next", "innovation", "S")),
    "cv_update_pos": (("xi", "P", "z", "R"), ("xi_next", "P_next", "innovation", "S")),
    "cv_update_pose": (("xi", "P", "z", "R"), ("xi_next", "P_next", "innovation", "S")),
}


@dataclass(frozen=True)
class EstimatorFunctions:
    """The emitted functions of both filters, the parameters they were built for, and where from."""

    functions: dict[str, ca.Function]
    params: dict[str, float]
    source: Path

    def __getitem__(self, name: str) -> ca.Function:
        return self.functions[name]

def from_source(source: str, origin: Path) -> EstimatorFunctions:
    """Build from the text of a generated estimator_functions.py; checks the signatures."""
    functions, params = read_builder(source, str(origin))
    for name, (ins, outs) in SIGNATURES.items():
        f = functions.get(name)
        if f is None or (tuple(f.name_in()), tuple(f.name_out())) != (ins, outs):
            raise InputError(str(origin), None, f"no function {name}{ins} -> {outs}; regenerate")
    return EstimatorFunctions(functions, params, origin)


def load_functions(path: str | Path | None = None) -> EstimatorFunctions:
    """Load a directory written by `wmr-codegen generate`; None means the packaged Table 1."""
    directory = packaged_generated_dir() if path is None else Path(path)
    module_file = directory / MODULE
    if not module_file.is_file():
        raise InputError(str(directory), None, f"no {MODULE}: not a directory written by 'wmr-codegen generate' (or an older one; regenerate)")
    manifest = read_generate_manifest(directory)
    loaded = from_source(module_file.read_text(), module_file)
    if manifest.get("params") != loaded.params:
        raise InputError(str(directory), None, f"manifest and {MODULE} disagree on the parameters; regenerate")
    return loaded


class Buffered:
    """A ca.Function called on preallocated numpy buffers (`Function.buffer`), about 50x faster
    than a call with numpy arguments. Inputs are read in column-major order; outputs come back
    as new arrays, vectors flat and matrices 2-D. One instance per thread: the buffers are shared."""

    def __init__(self, f: ca.Function) -> None:
        for i in range(f.n_in()):
            if not f.sparsity_in(i).is_dense():
                raise ValueError(f"{f.name()}: input {i} is not dense")
        for i in range(f.n_out()):
            if not f.sparsity_out(i).is_dense():
                raise ValueError(f"{f.name()}: output {i} is not dense")
        self.function = f
        self._buf, self._eval = f.buffer()
        self._args = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self._res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self._args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self._res):
            self._buf.set_res(i, memoryview(r))
        self._out_shapes = [f.size_out(i) for i in range(f.n_out())]

    def __call__(self, *args) -> list[np.ndarray]:
        for buf, x in zip(self._args, args, strict=True):
            buf[:] = np.ravel(np.asarray(x, dtype=float), order="F")
        self._eval()
        return [r.copy() if s[1] == 1 else r.reshape(s, order="F").copy() for r, s in zip(self._res, self._out_shapes)]
