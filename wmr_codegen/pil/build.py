"""Cross-compile the float32 controller and the PIL target program for a Cortex-M4F.

The controller objects are compiled exactly as `make arm` does (plus -fstack-usage),
the startup file, linker script and target program come from wmr_codegen/templates/.
No C library start-up code is linked, so nothing can bring in a heap behind our back;
the image's symbol table is checked for one anyway.
"""
from __future__ import annotations

import re
import subprocess
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from wmr_codegen.cbuild import FLOAT_FLAGS, STRICT_FLAGS
from wmr_codegen.cexport import template_text
from wmr_codegen.errors import InputError
from wmr_codegen.pil.toolchain import ARM_FLAGS, DEBIAN_PACKAGES

if TYPE_CHECKING:
    from wmr_codegen.controller.core import Controller
    from wmr_codegen.model import Model

SECTION_FLAGS = ["-ffunction-sections", "-fdata-sections"]
CONTROLLER_SOURCES = ("wmr_controller.c", "wmr_step_float.c")
ESTIMATOR_SOURCES = ("wmr_estimator.c", "wmr_est_float.c")
TARGET_TEMPLATES = ("pil_target.c", "startup_cortex_m4.c", "mps2_an386.ld")
HEAP_SYMBOLS = re.compile(r"^(malloc|calloc|realloc|free|_malloc_r|_calloc_r|_realloc_r|_free_r|_sbrk|_sbrk_r)$")
# The kernel's introspection functions are not on the call chain of a step.
_NOT_ON_STEP_CHAIN = re.compile(
    r"_(casadi_version|casadi_int_size|casadi_real_size|checkout|release|incref|decref|n_in|n_out|default_in|"
    r"name_in|name_out|sparsity_in|sparsity_out|work|work_bytes)$"
)


@dataclass
class TargetImage:
    elf: Path
    controller_linked_text: int  # code and constants of the controller (and estimator, raw) kept in the linked image
    controller_sizes: dict[str, int]  # text, data, bss of the controller objects
    image_sizes: dict[str, int]  # text, data, bss of the whole linked image
    stack_frames: dict[str, int]  # -fstack-usage of every controller function
    stack_bytes_static: int
    heap_symbols: list[str] = field(default_factory=list)


def export_c(model: "Model", controller: "Controller", dest: Path) -> Path:
    """Write the C export of this controller (the one that was built) under dest/c."""
    from wmr_codegen.cexport import export_c as write_export

    return write_export(controller, model.params, dest)


def _run(cmd: list[str], cwd: Path) -> str:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        err = proc.stderr.strip()
        if "nano.specs" in err or "cannot find -l" in err:
            raise InputError("environment", None, f"newlib for arm-none-eabi is missing; install the Debian packages {DEBIAN_PACKAGES}")
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{err}")
    return proc.stdout


def _sizes(out: str, row: str) -> dict[str, int]:
    m = re.search(rf"^\s*(\d+)\s+(\d+)\s+(\d+)\s+\d+\s+\w+\s+{row}", out, re.M)
    if not m:
        raise RuntimeError(f"unexpected arm-none-eabi-size output:\n{out}")
    return {"text": int(m.group(1)), "data": int(m.group(2)), "bss": int(m.group(3))}


def static_stack_bytes(frames: dict[str, int]) -> int:
    """The step's call chain from -fstack-usage: API frame + kernel frame(s) + its deepest leaf helper.

    wmr_controller_step_diag calls the kernel wmr_step_f, which calls CasADi's f0 (when
    not inlined) and small leaf helpers (sq, fmax, fabs, sign). libm is not compiled
    here, so its frames are not in this figure; the painted measurement includes them.
    """
    api = frames.get("wmr_controller_step_diag", 0)
    kernel = frames.get("wmr_step_f", 0) + frames.get("wmr_step_float_f0", 0)
    helpers = [v for k, v in frames.items() if k.startswith("wmr_step_float_") and k != "wmr_step_float_f0" and not _NOT_ON_STEP_CHAIN.search(k)]
    return api + kernel + max(helpers, default=0)


_MAP_SECTION_RE = re.compile(r"^ (\.(?:text|rodata)\S*)\s+0x[0-9a-f]+\s+0x([0-9a-f]+)\s+(\S+)$", re.M)


def linked_bytes(map_text: str, objects: list[str]) -> int:
    """Bytes of .text* and .rodata* input sections that the linker kept from these objects.

    This is what a firmware linked with --gc-sections pays: CasADi's introspection
    functions (names, sparsities, work sizes) are in the object files but never called.
    """
    start = map_text.find("Linker script and memory map")
    names = {Path(o).name for o in objects}
    return sum(int(m.group(2), 16) for m in _MAP_SECTION_RE.finditer(map_text[start:]) if Path(m.group(3)).name in names)


def static_estimator_stack_bytes(frames: dict[str, int]) -> int:
    """The estimator step's chain: API + the deeper of its two kernels (predict, correct) + a leaf helper."""
    kernels = max(frames.get("wmr_est_predict_f", 0) + frames.get("wmr_est_float_f0", 0),
                  frames.get("wmr_est_correct_f", 0) + frames.get("wmr_est_float_f1", 0))
    helpers = [v for k, v in frames.items() if k.startswith("wmr_est_float_") and k not in ("wmr_est_float_f0", "wmr_est_float_f1")
               and not _NOT_ON_STEP_CHAIN.search(k)]
    return frames.get("wmr_estimator_step", 0) + kernels + max(helpers, default=0)


def build_target(c_dir: Path, work: Path, opt: str = "-O2", raw: bool = False) -> TargetImage:
    """Compile and link the PIL image from the export in c_dir; returns its figures.

    raw: with the estimator firmware (c_dir holds its export too); the controller's figures
    then count the estimator's objects as well, and the static stack is the deeper of the two
    steps' chains (they run one after the other).
    """
    work.mkdir(parents=True, exist_ok=True)
    for name in TARGET_TEMPLATES:
        (work / name).write_text(template_text(name))
    cflags = [*STRICT_FLAGS, *FLOAT_FLAGS, *ARM_FLAGS, *SECTION_FLAGS, "-fstack-usage", opt, f"-I{c_dir}",
              *(["-DWMR_PIL_RAW"] if raw else [])]
    ours = (*CONTROLLER_SOURCES, *(ESTIMATOR_SOURCES if raw else ()))
    objects = []
    for src in (*(c_dir / s for s in ours), work / "pil_target.c", work / "startup_cortex_m4.c"):
        obj = work / (src.stem + ".o")
        _run(["arm-none-eabi-gcc", *cflags, "-c", str(src), "-o", str(obj)], work)
        objects.append(obj)
    elf = work / "wmr_pil.elf"
    _run(["arm-none-eabi-gcc", *ARM_FLAGS, "-nostartfiles", "--specs=nano.specs", "-T", str(work / "mps2_an386.ld"),
          "-Wl,--gc-sections", f"-Wl,-Map={work / 'wmr_pil.map'}", "-o", str(elf), *map(str, objects), "-lm", "-lc", "-lgcc"], work)
    ctl_objs = [str(o) for o in objects[: len(ours)]]
    controller_sizes = _sizes(_run(["arm-none-eabi-size", "-t", *ctl_objs], work), r"\(TOTALS\)")
    image_sizes = _sizes(_run(["arm-none-eabi-size", str(elf)], work), re.escape(str(elf)))
    frames: dict[str, int] = {}
    for src in ours:
        for line in (work / (Path(src).stem + ".su")).read_text().splitlines():
            where, size, _kind = line.split("\t")
            frames[where.rsplit(":", 1)[-1]] = int(size)
    symbols = _run(["arm-none-eabi-nm", str(elf)], work).split()
    heap = sorted({s for s in symbols if HEAP_SYMBOLS.match(s)})
    linked = linked_bytes((work / "wmr_pil.map").read_text(), ctl_objs)
    static = max(static_stack_bytes(frames), static_estimator_stack_bytes(frames)) if raw else static_stack_bytes(frames)
    return TargetImage(elf, linked, controller_sizes, image_sizes, frames, static, heap)
