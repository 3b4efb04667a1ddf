"""Reading and checking TOML and JSON input with errors that name the file and the key."""
from __future__ import annotations

import json
import math
import os
import re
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
# Magnitudes in SI units (kg, m, kg m^2). From a 1 mg micro-robot to a 10^9 kg
# machine; inside this box no term of the derived model over- or underflows a
# double (the emitted expressions are products of at most a dozen parameters).
MIN_MAGNITUDE = 1e-12
MAX_MAGNITUDE = 1e12


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, turning every failure into an InputError.

    Only a regular file is read (a FIFO, /dev/zero or a directory would block or
    never end), at most MAX_TOML_BYTES of it, nested at most MAX_NESTING deep.
    A UTF-8 byte-order mark is accepted.
    """
    p = Path(path)
    raw = read_regular_file(p, MAX_TOML_BYTES, "TOML file")
    text = utf8_text(raw, p)
    try:
        table = tomllib.loads(text)
    except RecursionError:
        raise InputError(str(p), None, f"nested more than {MAX_NESTING} levels deep") from None
    except ValueError as exc:  # TOMLDecodeError, and Python's limit on huge integer literals
        key = conflicting_key(text, str(exc))
        if key is not None:
            raise InputError(str(p), key, f"conflicts with an earlier definition (not valid TOML: {exc})") from None
        raise InputError(str(p), None, f"not valid TOML ({exc})") from None
    _check_nesting(table, str(p))
    return table


# tomllib's errors for a key defined twice, or a table or inline table added to: they give the
# position, not the key.
_CONFLICTS = ("Cannot overwrite a value", "Cannot declare", "Cannot mutate immutable namespace",
              "Cannot redefine namespace", "Duplicate inline table key")
_POSITION = re.compile(r"\((?:at line (\d+), column (\d+)|at end of document)\)$")
_PROBE = "__wmr_codegen_probe__"
# Statements are one line but for multi-line strings and arrays; look back this many lines at most.
_LOOK_BACK = 64


def conflicting_key(text: str, message: str) -> str | None:
    """The full dotted key of the statement a tomllib conflict error stops at, or None.

    Found with tomllib alone: the statement starts at the last line start before the
    error whose prefix parses; its key is what that statement defines, under the
    table that a probe key appended to the prefix lands in.
    """
    m = _POSITION.search(message)
    if not message.startswith(_CONFLICTS) or m is None:
        return None
    src = text.replace("\r\n", "\n")  # as tomllib reads it
    if m.group(1) is None:
        pos = len(src)
    else:
        line, column = int(m.group(1)), int(m.group(2))
        starts = [0] + [i + 1 for i, c in enumerate(src) if c == "\n"]
        pos = starts[line - 1] + column - 1 if line <= len(starts) else len(src)
    start = src.rfind("\n", 0, pos) + 1
    for _ in range(_LOOK_BACK):
        if _parses(src[:start]):
            return _statement_key(src[:start], src[start:pos])
        if start == 0:
            return None
        start = src.rfind("\n", 0, start - 1) + 1
    return None


def _parses(text: str) -> bool:
    try:
        tomllib.loads(text)
    except (ValueError, RecursionError):
        return False
    return True


def _statement_key(before: str, statement: str) -> str | None:
    stmt = statement.strip()
    if stmt.startswith("["):
        own = _key_path(stmt.lstrip("[").strip())
        return ".".join(own) if own else None
    table = _probe_path(before)
    for i, c in enumerate(stmt):
        if c == "=":
            own = _key_path(stmt[:i])
            if own is not None:
                return ".".join(table + own) if table is not None else ".".join(own)
    return None


def _key_path(key_text: str) -> list[str] | None:
    """The parts of a TOML key (dotted, quoted), read by tomllib itself."""
    try:
        node: Any = tomllib.loads(f"{key_text} = 0")
    except (ValueError, RecursionError):
        return None
    parts = []
    while isinstance(node, dict) and len(node) == 1:
        (k, node), = node.items()
        parts.append(_bare(k))
    return parts


def _probe_path(before: str) -> list[str] | None:
    """The table a key/value pair after `before` goes into: where a probe key lands."""
    try:
        doc: Any = tomllib.loads(before + f"{_PROBE} = 0\n")
    except (ValueError, RecursionError):
        return None
    stack: list[tuple[Any, list[str]]] = [(doc, [])]
    while stack:  # the probe is in exactly one table
        node, path = stack.pop()
        if isinstance(node, dict):
            if _PROBE in node:
                return path
            stack.extend((v, path + [_bare(k)]) for k, v in node.items())
        elif isinstance(node, list) and path:
            stack.extend((v, path[:-1] + [f"{path[-1]}[{i}]"]) for i, v in enumerate(node))
    return None


def _bare(part: str) -> str:
    """A key part as TOML writes it: bare when it can be, quoted otherwise."""
    return part if re.fullmatch(r"[A-Za-z0-9_-]+", part) else json.dumps(part)


def read_json(path: str | Path, max_bytes: int, what: str) -> Any:
    """Parse a JSON file (a manifest, a saved score), turning every failure into an InputError.

    The one reader of the JSON wmr-codegen reads back: a regular file of at most max_bytes,
    nested at most MAX_NESTING deep (the parser recurses: a file of 10 000 brackets would
    otherwise end in a RecursionError traceback). `what` names the kind of file ("manifest").
    """
    p = Path(path)
    raw = read_regular_file(p, max_bytes, what)
    text = utf8_text(raw, p)
    try:
        value = json.loads(text)
    except RecursionError:
        raise InputError(str(p), None, f"nested more than {MAX_NESTING} levels deep") from None
    except ValueError as exc:
        raise InputError(str(p), None, f"not valid JSON ({exc})") from None
    _check_nesting(value, str(p))
    return value


def utf8_text(raw: bytes, path: str | Path, bom: bool = True) -> str:
    """raw as UTF-8 text (a byte-order mark accepted when `bom`), or one line naming the file and the byte."""
    try:
        return raw.decode("utf-8-sig" if bom else "utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(str(path), None, f"not UTF-8 text (byte {exc.start})") from None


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
