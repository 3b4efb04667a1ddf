"""What every command shares: the argument parser class, the exit codes and option helpers."""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from wmr_codegen.errors import InputError

EXIT_BAD_INPUT = 2
EXIT_STALE = 1
# The exit status of a command that runs closed loops (simulate, pil): 0 when the run tracks
# (status ok), EXIT_RUN_FAILED when it did not reach its end (status stopped) or the machinery
# failed, EXIT_BAD_INPUT for bad input (an infeasible run included), EXIT_NOT_TRACKING when it
# ran and did not track (any other status: sim.verdict). 128 + N after signal N.
EXIT_OK = 0
EXIT_RUN_FAILED = 1
EXIT_NOT_TRACKING = 3
EXIT_CODES_HELP = (
    "exit status:\n"
    "  0    the run tracks: status ok, the steady-state max|e| within the tracking bound\n"
    "  1    the run failed: status stopped (non-finite state, failing integrator), or the machinery did\n"
    "  2    bad input, one line on stderr; a run no controller within the robot's limits can track is\n"
    "       refused so (infeasible: the target, by how much), unless --allow-infeasible\n"
    "  3    the run ran and did not track, one line on stderr: status estimator_diverged, infeasible,\n"
    "       wheel_speed_bound, torque_limit, above_bound or no_steady_state (summary.json says by how much)\n"
    "  130, 143  interrupted (SIGINT), terminated (SIGTERM); earlier output is kept"
)


def exit_status(status: str) -> int:
    """The exit status of a run whose verdict (sim.verdict) is `status`."""
    return EXIT_OK if status == "ok" else EXIT_RUN_FAILED if status == "stopped" else EXIT_NOT_TRACKING


def verdict_line(where: str, status: str, message: str) -> str:
    """The one line on stderr of a run that is not ok: its status and what happened."""
    what = "stopped" if status == "stopped" else f"did not track ({status})"
    return f"wmr-codegen: {where} {what}: {message}"


def tracking_bound_option(text: str | None) -> tuple[float, float] | None:
    """--tracking-bound E or E1,E2 (m), or None when not given; checked by the rule of every
    tracking bound (sim.scenario.tracking_bound)."""
    if text is None:
        return None
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError("command line", "--tracking-bound", f"must be a bound in m or E1,E2 (got {text!r})") from None
    from wmr_codegen.sim.scenario import tracking_bound

    return tracking_bound(vals if len(vals) != 1 else vals[0], "command line", "--tracking-bound")


class Parser(argparse.ArgumentParser):
    """argparse with the one-line error of every other bad input (exit 2, no usage dump)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        m = re.match(r"argument (\S+?)(?:/\S+)?: (.*)", message, re.S)
        key, reason = (m.group(1), m.group(2)) if m else (None, message)
        err = InputError("command line", key, f"{reason} (see '{self.prog} --help')")
        print(f"wmr-codegen: error: {err}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def floats(text: str | None, n: int, option: str) -> tuple[float, ...] | None:
    """'a,b,c' -> n floats, each at most the scenario files' MAX_MAGNITUDE (1e6) in magnitude
    (--noise=1e300,0,0 made the controller's output non-finite), or an InputError naming the option."""
    if text is None:
        return None
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != n or not all(v == v and abs(v) != float("inf") for v in vals):
        raise InputError("command line", option, f"must be {n} comma-separated numbers (got {text!r})")
    from wmr_codegen.sim.scenario import MAX_MAGNITUDE

    if max(abs(v) for v in vals) > MAX_MAGNITUDE:
        raise InputError("command line", option, f"each number must be at most {MAX_MAGNITUDE:g} in magnitude, as in a "
                                                 f"scenario file (got {text!r})")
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
