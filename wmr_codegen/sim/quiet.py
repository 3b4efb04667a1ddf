"""Keep CasADi's argument dump off the terminal.

When a CasADi Function fails, CasADi prints every input of the call to the C++
standard error (thousands of numbers for a collocation step) before raising.
The runner keeps one line of reason; `captured_stderr` diverts the rest, at
the file-descriptor level where C++ writes, into an anonymous temporary file
that disappears with it.
"""
from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterator


class Captured:
    """What was written to standard error inside the block (complete once it ends)."""

    text: str = ""


@contextlib.contextmanager
def captured_stderr(limit: int = 1 << 20) -> Iterator[Captured]:
    """Divert file descriptor 2 (and sys.stderr) for the block; keep at most `limit` bytes."""
    got = Captured()
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # no real stderr (an IDE, pytest capture)
        fd = 2
    sys.stderr.flush()
    with tempfile.TemporaryFile() as sink:
        saved = os.dup(fd)
        os.dup2(sink.fileno(), fd)
        try:
            yield got
        finally:
            try:
                sys.stderr.flush()
            except (OSError, ValueError):
                pass
            os.dup2(saved, fd)
            os.close(saved)
            sink.seek(0)
            got.text = sink.read(limit).decode("utf-8", "replace")
