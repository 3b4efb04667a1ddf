"""Ctrl-C stops the test run at once, also while a test runs a command in-process (the command
line turns SIGINT into exit status 130; tests/conftest.py raises it again in tests)."""
from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def test_sigint_during_an_in_process_command_stops_the_session_within_seconds():
    proc = subprocess.Popen([sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", "-o", "addopts=",
                             str(HERE / "_ctrl_c_probe.py")], cwd=HERE.parent, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        seen = ""
        while "started" not in seen:  # the command is running
            line = proc.stdout.readline()
            assert line, seen
            seen += line
        t0 = time.monotonic()
        proc.send_signal(signal.SIGINT)
        out = seen + proc.communicate(timeout=30)[0]
        waited = time.monotonic() - t0
    finally:
        proc.kill()
    assert proc.returncode == 2, out  # pytest's "interrupted"
    assert "KeyboardInterrupt" in out and "the next test ran" not in out, out
    assert waited < 5.0, waited
