"""The `wmr-codegen` parser, built from the command modules, and main(): run one command."""
from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Sequence

from wmr_codegen import interrupt
from wmr_codegen.cli import bench, frontier, generate, pil, replay, reproduce, simulate, sweep, tune
from wmr_codegen.cli.common import EXIT_BAD_INPUT, Parser
from wmr_codegen.errors import InputError
from wmr_codegen.interrupt import Terminated

# The exit statuses of every command (simulate and pil list their own in detail).
EXIT_STATUS_HELP = (
    "exit status:\n"
    "  0    done; simulate and pil: the run tracks (status ok)\n"
    "  1    simulate, pil: the run failed (status stopped); generate --check: the directory is stale;\n"
    "       any command: the machinery failed (no compiler, out of memory)\n"
    "  2    bad input, one line on stderr (a run no controller within the robot's limits can track included)\n"
    "  3    simulate, pil: the run ran and did not track, one line on stderr (summary.json's status says why)\n"
    "  130, 143  interrupted (SIGINT), terminated (SIGTERM)"
)
# Each command module has add_parser(sub) and run(args) -> exit code. The order is the
# order of `wmr-codegen --help`.
COMMANDS = {
    "generate": generate,
    "bench": bench,
    "simulate": simulate,
    "sweep": sweep,
    "reproduce": reproduce,
    "pil": pil,
    "frontier": frontier,
    "replay": replay,
    "tune": tune,
}


def build_parser() -> argparse.ArgumentParser:
    from wmr_codegen.version import __version__

    parser = Parser(
        prog="wmr-codegen",
        description=(
            "Derive, verify and generate code for a differential-drive robot with wheel slip "
            "and its robust adaptive tracking controller."
        ),
        epilog=EXIT_STATUS_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"wmr-codegen {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in COMMANDS.values():
        module.add_parser(sub)
    return parser


class QuietPipe:
    """stdout or stderr of a command whose reader may go away (`simulate ... | head -1`, a pager
    quit): once a write meets a closed pipe, the rest goes to /dev/null. The command's product is
    its output directory and its exit status, and stdout is a courtesy copy of what it wrote, so
    the run goes on, keeps what it writes and exits with its own status (docs/DECISIONS.md,
    "Input limits found by the third fuzz")."""

    def __init__(self, stream) -> None:
        self._stream, self.broken = stream, False

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._discard()
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._discard()

    def _discard(self) -> None:
        self.broken = True
        try:  # the stream's file descriptor now writes nowhere, so its buffer flushes at exit too
            fd = self._stream.fileno()
        except (AttributeError, OSError, ValueError):  # a stream without one (a test's capture)
            return
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, fd)
        os.close(devnull)
        try:
            self._stream.flush()
        except OSError:
            pass

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command. Bad input: one line on stderr, exit 2. SIGINT and SIGTERM
    unwind like an exception (exit 130 and 143), so temporary directories go and
    earlier output stays. A closed stdout or stderr (QuietPipe) changes nothing but what is shown."""
    streams = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = QuietPipe(sys.stdout), QuietPipe(sys.stderr)
    try:
        return _main(argv)
    finally:
        sys.stdout.flush()  # a pipe closed on the last, buffered lines (or --help's): met here, not at exit
        sys.stderr.flush()
        sys.stdout, sys.stderr = streams


def _main(argv: Sequence[str] | None) -> int:
    with interrupt.terminate_as_interrupt():
        try:
            parser = build_parser()
            args = parser.parse_args(argv)
            code = COMMANDS[args.command].run(args)
            interrupt.check()  # a signal whose exception a C extension swallowed
            return code
        except InputError as exc:
            print(f"wmr-codegen: error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except SystemExit:
            raise
        except BaseException as exc:  # noqa: BLE001 - sorted out below, or raised again
            signum = exc.signum if isinstance(exc, Terminated) else interrupt.received()
            if signum is None and isinstance(exc, KeyboardInterrupt):
                signum = signal.SIGINT
            if signum is not None:
                what = "interrupted" if signum == signal.SIGINT else f"terminated ({signal.Signals(signum).name})"
                # A command adds what it kept as a note (sweep: the chunks saved, and --resume).
                print("\nwmr-codegen: " + "; ".join([what, *getattr(exc, "__notes__", ())]), file=sys.stderr)
                return 128 + signum
            if isinstance(exc, MemoryError):
                print("wmr-codegen: error: out of memory", file=sys.stderr)
                return 1
            from wmr_codegen.cbuild import CompileError

            if isinstance(exc, CompileError):
                # The machine, not the input: no compiler, or the export does not build.
                print(f"wmr-codegen: error: the C controller could not be built: {exc}", file=sys.stderr)
                return 1
            raise
