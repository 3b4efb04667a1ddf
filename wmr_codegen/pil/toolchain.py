"""The cross toolchain and the emulator the PIL run needs, and the one-line error without them."""
from __future__ import annotations

import shutil
import subprocess

from wmr_codegen.errors import InputError

DEBIAN_PACKAGES = "qemu-system-arm gcc-arm-none-eabi libnewlib-arm-none-eabi"
TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm", "qemu-system-arm")


ARM_FLAGS = ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]


def _has_newlib() -> bool:
    """arm-none-eabi-gcc prints a bare name when it cannot find a library (no newlib)."""
    proc = subprocess.run(["arm-none-eabi-gcc", *ARM_FLAGS, "-print-file-name=libm.a"], capture_output=True, text=True)
    return proc.returncode == 0 and proc.stdout.strip() != "libm.a"


def missing_tools() -> list[str]:
    """The tools of TOOLS that are not on PATH, and newlib for a Cortex-M4F if it is missing."""
    missing = [t for t in TOOLS if shutil.which(t) is None]
    if shutil.which("arm-none-eabi-gcc") and not _has_newlib():
        missing.append("newlib (libm.a for the Cortex-M4F)")
    return missing


def require_tools() -> None:
    """Raise the CLI's one-line error (exit status 2) naming the Debian packages to install."""
    missing = missing_tools()
    if missing:
        raise InputError(
            "environment", None,
            f"{', '.join(missing)} not found; install the Debian packages {DEBIAN_PACKAGES}",
        )
