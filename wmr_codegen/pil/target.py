"""The emulated Cortex-M4F as a controller: QEMU runs the PIL image, frames go over FIFOs.

The target program (templates/pil_target.c) documents the frames. The host opens both
FIFOs read-write, so neither side blocks on open and a dead emulator is noticed (every
read waits with a timeout and checks that QEMU is still running).
"""
from __future__ import annotations

import os
import select
import struct
import subprocess
import time
from pathlib import Path

import numpy as np

MAGIC = 0x50524D57
VERSION = 1
VERSION_RAW = 5  # the target runs the estimator firmware too (pil_target.c built with -DWMR_PIL_RAW)
STEP, STOP, INIT = 1, 2, 3
QEMU_ARGS = ["-machine", "mps2-an386", "-cpu", "cortex-m4", "-icount", "shift=0",
             "-semihosting-config", "enable=on,target=native",
             "-display", "none", "-serial", "null", "-monitor", "none", "-nodefaults"]


class TargetError(RuntimeError):
    pass


class PilTarget:
    """One QEMU process running the controller; step() is one sample, as CController.step.

    raw: the target runs the estimator and the controller; step() takes the raw sensor frame
    (estimator.firmware.FRAME) and returns (tau, diag, meas); init_estimator() first.
    """

    def __init__(self, elf: Path, work: Path, n_mem: int, n_diag: int, timeout_s: float = 30.0, raw: bool = False):
        self.work, self.n_mem, self.n_diag, self.timeout_s, self.raw = Path(work), n_mem, n_diag, timeout_s, raw
        self._request = struct.Struct("<I15f" if raw else "<I10f")  # raw: room for init's pose (3) and params (12)
        self.work.mkdir(parents=True, exist_ok=True)
        for name in ("to_target.fifo", "from_target.fifo"):
            path = self.work / name
            if path.exists():
                path.unlink()
            os.mkfifo(path)
        self._to = os.open(self.work / "to_target.fifo", os.O_RDWR)
        self._from = os.open(self.work / "from_target.fifo", os.O_RDWR)
        self._log = open(self.work / "qemu.log", "wb")
        self.proc = subprocess.Popen(["qemu-system-arm", *QEMU_ARGS, "-kernel", str(elf)], cwd=self.work,
                                     stdin=subprocess.DEVNULL, stdout=self._log, stderr=subprocess.STDOUT)
        self._reply = struct.Struct(f"<iIII{2 + n_diag + n_mem + 5}f" if raw else f"<iII{2 + n_diag + n_mem}f")
        self.ticks: list[int] = []
        self.est_ticks: list[int] = []
        self.stack: list[int] = []
        self.mem_before: list[np.ndarray] = []
        self.inputs: list[np.ndarray] = []  # [meas (5), ref (4)] of each step: what the target's controller saw
        self.frames: list[np.ndarray] = []  # the raw frames sent (raw only)
        try:
            self._hello()
        except BaseException:
            self.close()
            raise

    def _read(self, n: int) -> bytes:
        buf = b""
        deadline = time.monotonic() + self.timeout_s
        while len(buf) < n:
            ready, _, _ = select.select([self._from], [], [], 0.2)
            if ready:
                buf += os.read(self._from, n - len(buf))
                continue
            if self.proc.poll() is not None:
                raise TargetError(f"QEMU exited with status {self.proc.returncode} ({self._log_tail()})")
            if time.monotonic() > deadline:
                raise TargetError(f"no reply from the target within {self.timeout_s:g} s")
        return buf

    def _log_tail(self) -> str:
        self._log.flush()
        text = (self.work / "qemu.log").read_text(errors="replace").strip()
        return text.splitlines()[-1][:200] if text else "no output"

    def _hello(self) -> None:
        head = struct.unpack("<9I", self._read(36))
        magic, version, real_size, n_mem, n_diag, state_bytes, cal_iters, cal_ticks, overhead = head
        if magic != MAGIC or version != (VERSION_RAW if self.raw else VERSION):
            raise TargetError(f"bad hello frame from the target: magic {magic:#x}, version {version}")
        if (real_size, n_mem, n_diag) != (4, self.n_mem, self.n_diag):
            raise TargetError(f"target has sizeof(wmr_real) {real_size}, {n_mem} memory, {n_diag} diagnostics; "
                              f"expected 4, {self.n_mem}, {self.n_diag}")
        self.inputs_hash = self._read(64).rstrip(b"\0").decode()
        self._mem = np.array(struct.unpack(f"<{n_mem}f", self._read(4 * n_mem)), dtype=float)
        self.state_bytes = state_bytes
        # The calibration loop is 2 instructions per iteration.
        self.instructions_per_tick = 2 * cal_iters / cal_ticks
        self.overhead_instructions = overhead / 1000 * self.instructions_per_tick

    def mem(self) -> np.ndarray:
        """The controller memory before the next step, as the target holds it."""
        return self._mem.copy()

    def init_estimator(self, pose0, params) -> None:
        """wmr_estimator_init on the target (raw only): the initial pose and wmr_est_params."""
        values = [*map(float, pose0), *map(float, params)]
        if len(values) > self._request.size // 4 - 1:
            raise ValueError(f"{len(values)} init values do not fit a request of {self._request.size} bytes")
        os.write(self._to, self._request.pack(INIT, *values, *([0.0] * (self._request.size // 4 - 1 - len(values)))))
        status = self._reply.unpack(self._read(self._reply.size))[0]
        if status != 0:
            raise RuntimeError(f"wmr_estimator_init returned {status} on the target")

    def step(self, meas, ref, dt: float) -> tuple[np.ndarray, ...]:
        """One sample: meas (or the raw frame) and ref in; (tau, diag), with raw (tau, diag, meas)."""
        values = [*map(float, meas), *map(float, ref), float(dt)]
        os.write(self._to, self._request.pack(STEP, *values, *([0.0] * (self._request.size // 4 - 1 - len(values)))))
        fields = self._reply.unpack(self._read(self._reply.size))
        status, ticks, stack = fields[:3]
        if status != 0:  # the loop stops there (sim.loop.port), and its verdict says so
            from wmr_codegen.sim.loop.port import StepRefused

            raise StepRefused(status, f"the target's {'estimator or controller' if self.raw else 'controller'}")
        head = 4 if self.raw else 3
        vals = np.array(fields[head:], dtype=float)
        self.mem_before.append(self._mem)
        seen = vals[2 + self.n_diag + self.n_mem :] if self.raw else np.asarray(meas, float)
        self.inputs.append(np.r_[seen, np.asarray(ref, float)])
        self.ticks.append(ticks)
        self.stack.append(stack)
        self._mem = vals[2 + self.n_diag : 2 + self.n_diag + self.n_mem]
        if self.raw:
            self.est_ticks.append(fields[3])
            self.frames.append(np.asarray(meas, float))
            return vals[:2], vals[2 : 2 + self.n_diag], seen
        return vals[:2], vals[2 : 2 + self.n_diag]

    def close(self) -> int | None:
        """Tell the target to stop and wait for QEMU; returns its exit status."""
        if self.proc.poll() is None:
            try:
                os.write(self._to, self._request.pack(STOP, *([0.0] * (self._request.size // 4 - 1))))
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        for fd in (self._to, self._from):
            try:
                os.close(fd)
            except OSError:
                pass
        self._log.close()
        return self.proc.returncode

    def instructions(self) -> np.ndarray:
        """Instructions of each step: SysTick ticks times the calibrated ratio, minus the timing overhead."""
        return np.array(self.ticks, dtype=float) * self.instructions_per_tick - self.overhead_instructions

    def estimator_instructions(self) -> np.ndarray:
        """The estimator's share of each step (raw only)."""
        return np.array(self.est_ticks, dtype=float) * self.instructions_per_tick - self.overhead_instructions
