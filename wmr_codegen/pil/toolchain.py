"""The cross toolchain and the emulator the PIL run needs, and the one-line error without them."""
from __future__ import annotations

import shutil

from wmr_codegen.errors import InputError

DEBIAN_PACKAGES = "qemu-system-arm gcc-arm-none-eabi libnewlib-arm-none-eabi"
TOOLS = ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm", "qemu-system-arm")


def missing_tools() -> list[str]:
    """The tools of TOOLS that are not on PATH (newlib is checked when linking)."""
    return [t for t in TOOLS if shutil.which(t) is None]


def require_tools() -> None:
    """Raise the CLI's one-line error (exit status 2) naming the Debian packages to install."""
    missing = missing_tools()
    if missing:
        raise InputError(
            "environment", None,
            f"{', '.join(missing)} not found; install the Debian packages {DEBIAN_PACKAGES}",
        )
