"""Run by tests/test_ctrl_c.py in a pytest of its own: an in-process command that waits for a signal."""
from __future__ import annotations

import sys
import time


def test_a_command_that_waits(monkeypatch):
    from wmr_codegen.cli import app, main

    def wait(args) -> int:
        print("started", flush=True)
        time.sleep(60)
        return 0

    monkeypatch.setattr(app.COMMANDS["bench"], "run", wait)
    main(["bench"])


def test_the_next_test_is_not_run():
    print("the next test ran", file=sys.stderr)
