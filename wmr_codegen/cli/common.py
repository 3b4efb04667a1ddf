"""What every command shares: the argument parser class, the exit codes and option helpers."""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from wmr_codegen.errors import InputError

EXIT_BAD_INPUT = 2
EXIT_STALE = 1


class Parser(argparse.ArgumentParser):
    """argparse with the one-line error of every other bad input (exit 2, no usage dump)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        m = re.match(r"argument (\S+?)(?:/\S+)?: (.*)", message, re.S)
        key, reason = (m.group(1), m.group(2)) if m else (None, message)
        err = InputError("command line", key, f"{reason} (see '{self.prog} --help')")
        print(f"wmr-codegen: error: {err}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def floats(text: str | None, n: int, option: str) -> tuple[float, ...] | None:
    """'a,b,c' -> n floats, or an InputError naming the option."""
    if text is None:
        return None
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != n or not all(v == v and abs(v) != float("inf") for v in vals):
        raise InputError("command line", option, f"must be {n} comma-separated numbers (got {text!r})")
    return vals


def path_arg(text: str) -> Path:
    """argparse type of a FILE or DIR option: an empty string would be Path("."), the current
    directory (`--sensors ""` said `.: is a directory`), so it is refused by the option's name."""
    return Path(name_arg(text))


def name_arg(text: str) -> str:
    """argparse type of a NAME|FILE option (a packaged name or a path): not empty."""
    if text == "":
        raise argparse.ArgumentTypeError("is empty: give a name or a path")
    return text
