"""Reading a path CSV: a header naming the columns (x, y or t, x, y), then one point a line.

Every failure is an InputError naming the file, the line and the reason (exit 2). Lines that are
empty or start with '#' are skipped. docs/DECISIONS.md, "Input limits", gives the limits.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from wmr_codegen.errors import InputError
from wmr_codegen.tomlio import read_regular_file

MAX_PATH_BYTES = 8 << 20  # 8 MiB: a planner's path of 10^5 points at full precision fits
MAX_PATH_POINTS = 100_000
MAX_COORDINATE = 1e6  # m or s, as every number of a scenario (sim.scenario.MAX_MAGNITUDE)
FORMS = {("x", "y"): "waypoints", ("t", "x", "y"): "timed poses"}


def read_path_csv(path: Path) -> tuple[str, np.ndarray, list[int]]:
    """(form, rows (n, columns), the file's line number of each row) of a path CSV."""
    f = str(path)
    raw = read_regular_file(path, MAX_PATH_BYTES, "CSV file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(f, None, f"not UTF-8 text (byte {exc.start})") from None
    rows: list[list[float]] = []
    lines: list[int] = []
    header: tuple[str, ...] | None = None
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        cells = [c.strip() for c in stripped.split(",")]
        if header is None:
            header = tuple(c.lower() for c in cells)
            if header not in FORMS:
                raise InputError(f, f"line {number}", f"the header must be 'x,y' (waypoints) or 't,x,y' (timed poses) (got {stripped[:80]!r})")
            continue
        if len(cells) != len(header):
            raise InputError(f, f"line {number}", f"has {len(cells)} values, the header names {len(header)} ({','.join(header)})")
        if len(rows) == MAX_PATH_POINTS:
            raise InputError(f, f"line {number}", f"more than {MAX_PATH_POINTS} points (the limit of a path file)")
        values = []
        for name, cell in zip(header, cells):
            try:
                x = float(cell)
            except ValueError:
                raise InputError(f, f"line {number}", f"column {name}: not a number (got {cell[:40]!r})") from None
            if not math.isfinite(x):
                raise InputError(f, f"line {number}", f"column {name}: not finite (got {cell[:40]!r})")
            if abs(x) > MAX_COORDINATE:
                raise InputError(f, f"line {number}", f"column {name}: must be at most {MAX_COORDINATE:g} in magnitude (got {cell[:40]})")
            values.append(x)
        rows.append(values)
        lines.append(number)
    if header is None:
        raise InputError(f, None, "no header: the first line must be 'x,y' (waypoints) or 't,x,y' (timed poses)")
    return FORMS[header], np.array(rows, dtype=float).reshape(-1, len(header)), lines
