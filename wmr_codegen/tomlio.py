"""Reading and checking TOML input with errors that name the file and the key."""
from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from wmr_codegen.errors import InputError


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, turning every failure into an InputError."""
    p = Path(path)
    try:
        text = p.read_bytes()
    except OSError as exc:
        raise InputError(str(p), None, f"cannot read ({exc.strerror or exc})") from None
    try:
        return tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError:
        raise InputError(str(p), None, "not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(str(p), None, f"not valid TOML ({exc})") from None


def check_keys(
    table: Mapping[str, Any], allowed: Iterable[str], file: str, prefix: str = "",
    required: Iterable[str] = (),
) -> None:
    """Reject unknown keys and report the first missing required one."""
    allowed = list(allowed)
    for key in table:
        if key not in allowed:
            raise InputError(file, prefix + key, f"unknown key (allowed: {', '.join(allowed)})")
    for key in required:
        if key not in table:
            raise InputError(file, prefix + key, "missing")


def number(
    value: Any, file: str, key: str, *, positive: bool = False, nonnegative: bool = False
) -> float:
    """A finite real number, optionally positive or non-negative."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(file, key, f"not a number (got {value!r})")
    x = float(value)
    if not math.isfinite(x):
        raise InputError(file, key, f"not finite (got {value!r})")
    if positive and not x > 0:
        raise InputError(file, key, f"must be positive (got {value!r})")
    if nonnegative and not x >= 0:
        raise InputError(file, key, f"must not be negative (got {value!r})")
    return x
