"""Reading and checking TOML input with errors that name the file and the key."""
from __future__ import annotations

import math
import os
import stat
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from wmr_codegen.errors import InputError

# Every input wmr-codegen reads is a few hundred bytes; 1 MiB leaves room for
# comments and long arrays while bounding time and memory (docs/DECISIONS.md, "Input limits").
MAX_TOML_BYTES = 1 << 20
# The deepest schema is three tables (slip.gamma_R.offset); arrays add a level or two.
MAX_NESTING = 16


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, turning every failure into an InputError.

    Only a regular file is read (a FIFO, /dev/zero or a directory would block or
    never end), at most MAX_TOML_BYTES of it, nested at most MAX_NESTING deep.
    A UTF-8 byte-order mark is accepted.
    """
    p = Path(path)
    raw = read_regular_file(p, MAX_TOML_BYTES, "TOML file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(str(p), None, f"not UTF-8 text (byte {exc.start})") from None
    try:
        table = tomllib.loads(text)
    except RecursionError:
        raise InputError(str(p), None, f"nested more than {MAX_NESTING} levels deep") from None
    except ValueError as exc:  # TOMLDecodeError, and Python's limit on huge integer literals
        raise InputError(str(p), None, f"not valid TOML ({exc})") from None
    _check_nesting(table, str(p))
    return table


def read_regular_file(p: Path, max_bytes: int, what: str) -> bytes:
    """The bytes of a regular file of at most max_bytes; anything else is an InputError naming p.

    `what` names the expected kind of file in the message ("TOML file").
    """
    # O_NONBLOCK: opening a FIFO without a writer must not hang; fstat then refuses it.
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOCTTY", 0)
    try:
        fd = os.open(p, flags)
    except OSError as exc:
        raise InputError(str(p), None, f"cannot read ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise InputError(str(p), None, f"is a directory, not a {what}")
        if not stat.S_ISREG(st.st_mode):
            raise InputError(str(p), None, "not a regular file (a device, FIFO or socket); refusing to read it")
        if st.st_size > max_bytes:
            raise InputError(str(p), None, f"larger than the limit of {max_bytes} bytes (got {st.st_size})")
        chunks, size = [], 0
        while size <= max_bytes:  # the file may grow while we read it
            chunk = os.read(fd, max_bytes + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        if size > max_bytes:
            raise InputError(str(p), None, f"larger than the limit of {max_bytes} bytes")
        return b"".join(chunks)
    except OSError as exc:
        raise InputError(str(p), None, f"cannot read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


def _check_nesting(table: Any, file: str) -> None:
    """Dotted table headers nest without recursion in the parser; count levels iteratively."""
    stack: list[tuple[Any, int]] = [(table, 0)]
    while stack:
        node, depth = stack.pop()
        if depth > MAX_NESTING:
            raise InputError(file, None, f"nested more than {MAX_NESTING} levels deep")
        children = node.values() if isinstance(node, dict) else node if isinstance(node, list) else ()
        stack.extend((child, depth + 1) for child in children if isinstance(child, (dict, list)))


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


def table(value: Any, file: str, key: str, allowed: Iterable[str]) -> dict[str, Any]:
    """A TOML table; anything else (a number, a string, an array) is refused by name."""
    if not isinstance(value, dict):
        raise InputError(file, key, f"must be a table of {', '.join(allowed)} (got {value!r})")
    return value


def number(
    value: Any, file: str, key: str, *, positive: bool = False, nonnegative: bool = False,
    bound: float | None = None,
) -> float:
    """A finite real number, optionally positive or non-negative, optionally |x| <= bound."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(file, key, f"not a number (got {value!r})")
    try:
        x = float(value)
    except OverflowError:  # a TOML integer beyond the range of a double
        raise InputError(file, key, f"out of the range of a double (got {value!r})") from None
    if not math.isfinite(x):
        raise InputError(file, key, f"not finite (got {value!r})")
    if positive and not x > 0:
        raise InputError(file, key, f"must be positive (got {value!r})")
    if nonnegative and not x >= 0:
        raise InputError(file, key, f"must not be negative (got {value!r})")
    if bound is not None and abs(x) > bound:
        raise InputError(file, key, f"must be at most {bound:g} in magnitude (got {value!r})")
    return x
