"""SIGTERM handled like SIGINT: an exception, so every `finally` cleans up.

Python turns SIGINT into KeyboardInterrupt but dies on SIGTERM without
unwinding, which left temporary output directories behind. `Terminated`
subclasses KeyboardInterrupt so that code cleaning up after an interrupt
cleans up after a termination too.
"""
from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

# Signals that end a run; blocked while an output directory is swapped into place.
ENDING_SIGNALS = tuple(s for s in (getattr(signal, "SIGINT", None), getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None)


class Terminated(KeyboardInterrupt):
    """Raised in the main thread when the process receives SIGTERM (or SIGHUP)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


# Signals received inside terminate_as_interrupt(). An exception raised by a handler
# can be lost or turned into another one when it fires inside a C extension (SWIG
# code of CasADi returns "a result with an exception set", a SystemError); the record
# is what the CLI trusts.
_received: list[int] = []


def _on_signal(signum: int, frame: object) -> None:
    _received.append(signum)
    if signum == getattr(signal, "SIGINT", None):
        raise KeyboardInterrupt
    raise Terminated(signum)


def received() -> int | None:
    """The first ending signal received inside terminate_as_interrupt(), if any."""
    return _received[0] if _received else None


def check() -> None:
    """Raise again for a signal whose exception was swallowed: call at safe points."""
    signum = received()
    if signum is not None:
        raise KeyboardInterrupt if signum == getattr(signal, "SIGINT", None) else Terminated(signum)


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM and SIGHUP raise Terminated and SIGINT KeyboardInterrupt,
    and every such signal is recorded (see received()); the old handlers come back after.

    Only default handlers are replaced (a host program's own stay), and only in
    the main thread, where Python runs signal handlers.
    """
    previous = {}
    _received.clear()
    if threading.current_thread() is threading.main_thread():
        for sig in ENDING_SIGNALS:
            default = signal.default_int_handler if sig == getattr(signal, "SIGINT", None) else signal.SIG_DFL
            if signal.getsignal(sig) == default:
                previous[sig] = signal.signal(sig, _on_signal)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        _received.clear()


@contextlib.contextmanager
def signals_blocked() -> Iterator[None]:
    """Hold SIGINT, SIGTERM and SIGHUP until the block ends, then act on the first one.

    Used around the few renames that swap an output directory into place and
    around the removal of a temporary directory, so that no signal can leave
    the previous output half-moved or a temporary directory half-deleted.

    The holding is done at the Python level (a recording handler), not with
    pthread_sigmask: the process has other threads (OpenBLAS, CasADi) that
    would receive a signal masked in the main thread alone, and Python would
    then run the handler in the main thread at once. Off the main thread,
    where no handler can be set, the block runs unprotected.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []

    def hold(signum: int, frame: object) -> None:
        pending.append(signum)

    saved = {}
    for sig in ENDING_SIGNALS:
        try:
            saved[sig] = signal.signal(sig, hold)
        except (ValueError, OSError):  # not settable here
            pass
    try:
        yield
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)
        if pending:
            signum = pending[0]
            handler = saved.get(signum)
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(signum)
