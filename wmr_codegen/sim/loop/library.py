"""The compiled lane library of a closed loop, and its cache keyed by the inputs.

The key is the SHA-256 of what the library is a function of: the loop's
code (the package sources that shape the graph), the model (its generated
source and parameters), the controller configuration, the scenario's
compiled-in signals (the slips, by their serialized SX; the target is the
reference stream, a run-time input), the rate and substeps, the variant
(lanes, instruction set), CasADi's version and the compiler (its name, its
`--version` line and the flags). None of that needs the CasADi graph, so a
hit loads the library without building one. Beside each library lives a
sidecar JSON with those inputs written out, the loop's layout, the
controller's initial memory and the library's own SHA-256: an entry whose
sidecar disagrees with the inputs or with the file (stale, foreign, or
half-written by a crashed process) is never loaded; it is rebuilt.
"""
from __future__ import annotations

import ctypes
import dataclasses
import functools
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from wmr_codegen.errors import InputError
from wmr_codegen.tomlio import read_json

FORMAT = 1
# Vector extensions need GNU C; the scalar build is plain C99. No FMA contraction, so that
# every build computes what the SX virtual machine computes, and the lanes what the scalar does.
COMMON_FLAGS = ["-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-math-errno"]
ISA_FLAGS = {"native": ["-march=native"], "portable": []}
# The package sources whose text shapes the loop's graph: a change to any of them is a new key.
_CODE = ("controller/config.py", "controller/core.py", "controller/knobs.py", "controller/laws.py", "sim/loop/accumulator.py", "sim/loop/definition.py",
         "sim/loop/lanes_c.py", "sensors/stage.py", "estimator/filter.py", "estimator/firmware.py", "sim/plant.py", "templates/loop_driver.c",
         "templates/sil_driver.c")


@functools.lru_cache(maxsize=1)
def native_lanes() -> int:
    """8 doubles per vector with AVX-512, 4 with AVX2, else 2 (SSE2 and the like)."""
    try:
        flags = next((ln for ln in Path("/proc/cpuinfo").read_text().splitlines() if ln.startswith("flags")), "")
    except OSError:
        flags = ""
    return 8 if " avx512f" in flags else 4 if " avx2" in flags else 2


def default_vmath() -> str:
    """glibc's vector sin/cos/exp/pow on x86-64 Linux, else the exact lane loops over libm."""
    import platform

    return "libmvec" if sys.platform.startswith("linux") and platform.machine() in ("x86_64", "AMD64") else "libm"


def cache_dir() -> Path:
    """Where compiled closed loops live: $WMR_CODEGEN_CACHE, else the user's cache directory."""
    env = os.environ.get("WMR_CODEGEN_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or (
        os.path.join(os.environ.get("LOCALAPPDATA", ""), "wmr-codegen") if sys.platform == "win32" else
        os.path.expanduser("~/Library/Caches") if sys.platform == "darwin" else os.path.expanduser("~/.cache")
    )
    return Path(base) / "wmr-codegen" / "closed-loop"


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    root = Path(__file__).resolve().parents[2]  # wmr_codegen/
    h = hashlib.sha256()
    for rel in _CODE:
        h.update(rel.encode() + b"\0" + (root / rel).read_bytes() + b"\0")
    return h.hexdigest()


@functools.lru_cache(maxsize=4)
def compiler_identity(cc: str) -> str:
    """The compiler's name and the first line of its --version (a compiler upgrade is a new key)."""
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        out = ""
    return f"{Path(cc).name}: {(out.splitlines() or [''])[0].strip()}"


def flags(lanes: int, isa: str, vmath: str = "libm") -> list[str]:
    """Plain C99 for the scalar build over libm; GNU C where vector types appear."""
    return [*COMMON_FLAGS, "-std=c99" if lanes == 1 and vmath == "libm" else "-std=gnu99", *ISA_FLAGS[isa]]


def key_of(inputs: dict) -> str:
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()[:32]


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@dataclasses.dataclass
class Entry:
    """A library in the cache and what its sidecar says of it."""

    library: Path
    meta: dict
    compile_s: float = 0.0
    built: bool = False


def lookup(inputs: dict) -> Entry | None:
    """The cached library for exactly these inputs, or None (missing, stale, foreign or damaged)."""
    key = key_of(inputs)
    lib, side = cache_dir() / f"loop_{key}.so", cache_dir() / f"loop_{key}.json"
    try:
        meta = read_json(side, 1 << 20, "cache entry")
        if not isinstance(meta, dict) or meta.get("format") != FORMAT or meta.get("inputs") != json.loads(json.dumps(inputs)):
            return None
        if meta.get("library_sha256") != _sha256(lib):
            return None
    except (OSError, InputError):
        return None
    return Entry(lib, meta)


def build(inputs: dict, cc: str, source: Callable[[], tuple[str, dict]]) -> Entry:
    """Compile source() = (C text, sidecar facts) into the cache under the inputs' key, atomically."""
    key = key_of(inputs)
    directory = cache_dir()
    directory.mkdir(parents=True, exist_ok=True)
    c_text, facts = source()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=directory, prefix=".build-") as tmp:
        c_file, out = Path(tmp) / "wmr_closed_loop.c", Path(tmp) / "lib.so"
        c_file.write_text(c_text)
        cmd = [cc, *inputs["flags"], "-o", str(out), str(c_file), *inputs["libs"]]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling the closed loop failed: {' '.join(cmd)}\n{proc.stderr[-2000:]}")
        meta = {"format": FORMAT, "inputs": inputs, **facts, "library_sha256": _sha256(out)}
        side = Path(tmp) / "meta.json"
        side.write_text(json.dumps(meta, indent=1, sort_keys=True))
        lib = directory / f"loop_{key}.so"
        # The library first, then its sidecar: a reader between the two sees a checksum
        # mismatch and rebuilds; it never loads a library its sidecar does not describe.
        os.replace(out, lib)
        os.replace(side, directory / f"loop_{key}.json")
    return Entry(lib, json.loads(json.dumps(meta)), time.perf_counter() - t0, True)


Draws = Callable[[int, np.ndarray], None]


def reference_buffer(ref: np.ndarray, n: int) -> np.ndarray:
    """The reference stream as the libraries read it: (n, 4) C-contiguous doubles, one row a sample."""
    buf = np.ascontiguousarray(ref, dtype=float)
    if buf.shape != (n, 4):
        raise ValueError(f"the reference stream must be (n, 4) = ({n}, 4) (got {buf.shape})")
    return buf


class LaneLibrary:
    """`wmr_loop_run` of a compiled loop, called through ctypes on numpy buffers (GIL released)."""

    def __init__(self, path: Path, n_s: int, n_theta: int, n_noise: int, n_y: int):
        self.path = path
        self._lib = ctypes.CDLL(str(path))
        self._run = self._lib.wmr_loop_run
        self._run.restype = ctypes.c_int
        self._run.argtypes = [ctypes.c_long] * 5 + [ctypes.c_void_p] * 3 + [ctypes.c_long, ctypes.c_void_p, ctypes.c_void_p]
        self.lanes = int(self._lib.wmr_loop_lanes())
        self.n_s, self.n_theta, self.n_noise, self.n_y = n_s, n_theta, n_noise, n_y

    def run(self, theta: np.ndarray, state: np.ndarray, n: int, ref: np.ndarray, noise: np.ndarray | Draws | None = None,
            record: bool = False, threads: int = 1) -> tuple[np.ndarray, np.ndarray | None]:
        """Runs (the columns of theta and state) over n samples: final state, and y (n, n_y, R) if record.

        ref: the reference stream (n, 4), one buffer that every run and thread reads.

        noise: (R, n, n_noise) standard normal draws, or a function draws(j, out) that
        fills run j's (called in the thread that runs it: numpy releases the GIL while it
        draws), or None. The runs are padded to a whole number of lanes with copies of
        the last; a lane's result does not depend on its neighbours.
        """
        R = theta.shape[1]
        width = -(-R // self.lanes) * self.lanes
        pad = lambda a: np.ascontiguousarray(np.concatenate([a, np.repeat(a[..., -1:], width - R, axis=-1)], axis=-1) if width > R else a, dtype=float)  # noqa: E731
        th, st = pad(theta), pad(state).copy()
        rf = reference_buffer(ref, n)
        nz = None if noise is None or callable(noise) else np.ascontiguousarray(noise[np.minimum(np.arange(width), R - 1)], dtype=float)
        y = np.empty((n, self.n_y, width)) if record else None
        blocks = width // self.lanes
        per = -(-blocks // max(1, min(threads, blocks))) * self.lanes
        spans = [(r0, min(r0 + per, width)) for r0 in range(0, width, per)]
        ptr = lambda a: None if a is None else a.ctypes.data  # noqa: E731

        def call(span: tuple[int, int]) -> None:
            if not callable(noise):
                status = self._run(n, 0, width, span[0], span[1], ptr(th), ptr(st), ptr(nz), 0, ptr(rf), ptr(y))
            else:
                # One block of draws at a time in a buffer this thread reuses: no page faults
                # on a fresh chunk-sized buffer, and memory for one block only.
                block = np.empty((self.lanes, n, self.n_noise))
                status = 0
                for r in range(span[0], span[1], self.lanes):
                    for j in range(self.lanes):
                        noise(min(r + j, R - 1), block[j])
                    status |= self._run(n, 0, width, r, r + self.lanes, ptr(th), ptr(st), ptr(block), r, ptr(rf), ptr(y))
            if status != 0:
                raise RuntimeError(f"{self.path.name}: wmr_loop_run refused its arguments")

        if len(spans) > 1:
            with ThreadPoolExecutor(max_workers=len(spans)) as pool:
                list(pool.map(call, spans))
        else:
            call(spans[0])
        return st[:, :R], (None if y is None else y[:, :, :R])
