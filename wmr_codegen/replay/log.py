"""A recorded sensor log: what a robot's firmware received, stream by stream, each with its own times.

`SensorLog` holds the streams in SI units: the wheel encoders' angles, the gyro's yaw rate, the
pose fixes with the time each describes (its measurement time) and the time it arrived, and,
when the log has them, the commanded torques and the ground truth. The streams need not share
times or rates; replay.grid puts them on the firmware's control grid.

The CSV format (`read_csv`, `write_csv`; also in the README and `wmr-codegen replay --help`):
one header row of column names with their unit in brackets, then one row per arrival time.
Every row has `t` (when its readings arrived, on the firmware's clock) and any of the groups
below; a group's cells are all given or all empty in a row (empty: that sensor had nothing
then). Rows are in order of t; a stream's times increase strictly, and no two fixes describe
the same time (they may describe times out of order). Every value, in SI, is within its
quantity's magnitude limit (LIMITS).

  group     columns                                   units
  t         t                                          s, ms, us, ns
  encoders  enc_R, enc_L (wheel angles)                rad, deg, counts (needs --sensors' counts_per_rev)
  gyro      gyro (yaw rate)                            rad/s, deg/s
  fix       fix_time (what time the fix describes),    s, ms, us, ns
            fix_x, fix_y, [fix_theta]                  m, mm; rad, deg
  torque    tau_R, tau_L (commanded, optional)         N m
  truth     true_x, true_y, true_theta (optional)      m, mm; rad, deg

encoders, gyro and fix are required columns (a log without fixes leaves the fix cells empty).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wmr_codegen.errors import InputError

# A log is read whole into memory: 10^7 rows is 2.8 h at 1 kHz, and about 2 GB of text.
MAX_ROWS = 10_000_000
MAX_BYTES = 2 << 30

# Each quantity's accepted units and their factor to SI.
TIME = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
LENGTH = {"m": 1.0, "mm": 1e-3}
ANGLE = {"rad": 1.0, "deg": math.pi / 180}
RATE = {"rad/s": 1.0, "deg/s": math.pi / 180}
TORQUE = {"N m": 1.0, "Nm": 1.0}
ENCODER = {**ANGLE, "counts": None}  # counts: times 2 pi / counts_per_rev
UNITS = {"t": TIME, "enc_R": ENCODER, "enc_L": ENCODER, "gyro": RATE, "fix_time": TIME, "fix_x": LENGTH, "fix_y": LENGTH,
         "fix_theta": ANGLE, "tau_R": TORQUE, "tau_L": TORQUE, "true_x": LENGTH, "true_y": LENGTH, "true_theta": ANGLE}
GROUPS = {"encoders": ("enc_R", "enc_L"), "gyro": ("gyro",), "fix": ("fix_time", "fix_x", "fix_y"),
          "torque": ("tau_R", "tau_L"), "truth": ("true_x", "true_y", "true_theta")}
REQUIRED = ("encoders", "gyro", "fix")
# The units write_csv uses (SI).
SI = {"t": "s", "enc_R": "rad", "enc_L": "rad", "gyro": "rad/s", "fix_time": "s", "fix_x": "m", "fix_y": "m", "fix_theta": "rad",
      "tau_R": "N m", "tau_L": "N m", "true_x": "m", "true_y": "m", "true_theta": "rad"}
_HEADER = re.compile(r"^\s*([A-Za-z_]+)\s*\[([^\]]*)\]\s*$")
# The largest magnitude of each quantity, in SI (docs/DECISIONS.md, "Replay: its verdict and its
# limits"): far above any reading, and low enough that the float32 firmware and the figures
# (squares, NIS, NEES) stay finite. A cell above it is a fault of the log, not a reading.
LIMITS = {"time": (1e10, "s"), "angle": (1e10, "rad"), "rate": (1e3, "rad/s"), "position": (1e7, "m"), "heading": (1e6, "rad"),
          "torque": (1e6, "N m")}
QUANTITY = {"t": "time", "fix_time": "time", "enc_R": "angle", "enc_L": "angle", "gyro": "rate", "fix_x": "position",
            "fix_y": "position", "true_x": "position", "true_y": "position", "fix_theta": "heading", "true_theta": "heading",
            "tau_R": "torque", "tau_L": "torque"}


def above_limit(name: str, values: np.ndarray) -> np.ndarray:
    """Which of a column's SI values (NaN: empty) are above its quantity's magnitude limit."""
    limit = LIMITS[QUANTITY[name]][0]
    with np.errstate(invalid="ignore"):
        return np.abs(values) > limit


def limit_reason(name: str, shown: str) -> str:
    limit, unit = LIMITS[QUANTITY[name]]
    return f"{shown} is above {limit:g} {unit} in magnitude, the limit for a {QUANTITY[name]} (not a reading)"


@dataclass(frozen=True)
class Stream:
    """Samples of one sensor: times t (n,) and values (n, m), SI."""

    t: np.ndarray
    values: np.ndarray

    @property
    def n(self) -> int:
        return int(self.t.size)


@dataclass(frozen=True)
class SensorLog:
    """The streams of one log (SI units). fixes.values: [x, y, theta] (theta NaN without heading),
    fix_time: what time each fix describes (fixes.t is when it arrived)."""

    encoders: Stream  # wheel angles [phi_R, phi_L], rad
    gyro: Stream  # yaw rate, rad/s
    fixes: Stream  # [x, y, theta] at arrival times
    fix_time: np.ndarray  # measurement times of the fixes
    torque: Stream | None = None  # commanded [tau_R, tau_L], N m
    truth: Stream | None = None  # [x_M, y_M, theta]
    source: str = ""
    facts: dict = field(default_factory=dict)  # how the log was read (e.g. the topics of a ROS log)

    @property
    def fix_heading(self) -> bool:
        return bool(self.fixes.n) and not np.isnan(self.fixes.values[:, 2]).all()

    @property
    def median_fix_delay(self) -> float | None:
        """The median of arrival - fix_time over the fixes, s (None without fixes): the latency the log measures."""
        return float(np.median(self.fixes.t - self.fix_time)) if self.fixes.n else None


def _parse_header(names: list[str], f: str) -> dict[str, tuple[int, float | None, str]]:
    """column name -> (index, factor to SI, unit): every column named and with a known unit."""
    out: dict[str, tuple[int, float | None, str]] = {}
    for i, raw in enumerate(names):
        m = _HEADER.match(raw)
        if not m:
            raise InputError(f, f"row 1, column {i + 1}", f"header {raw!r} is not NAME[UNIT] (for example 'gyro[rad/s]'); "
                             f"the columns are {', '.join(UNITS)}")
        name, unit = m.group(1), " ".join(m.group(2).split())
        if name not in UNITS:
            raise InputError(f, f"row 1, column {raw}", f"unknown column {name!r} (known: {', '.join(UNITS)})")
        if unit not in UNITS[name]:
            raise InputError(f, f"row 1, column {raw}", f"unit {unit!r} is not one of {', '.join(UNITS[name])}")
        if name in out:
            raise InputError(f, f"row 1, column {raw}", f"column {name!r} given twice")
        out[name] = (i, UNITS[name][unit], unit)
    if "t" not in out:
        raise InputError(f, "row 1, column t", "missing: every row needs the time t[s] its readings arrived")
    for group in REQUIRED:
        for name in GROUPS[group]:
            if name not in out:
                raise InputError(f, f"row 1, column {name}", f"missing: the {group} columns {', '.join(GROUPS[group])} are required")
    for group in ("torque", "truth"):
        have = [n for n in GROUPS[group] if n in out]
        if have and len(have) < len(GROUPS[group]):
            missing = next(n for n in GROUPS[group] if n not in out)
            raise InputError(f, f"row 1, column {missing}", f"missing: the {group} columns come together ({', '.join(GROUPS[group])})")
    return out


def read_csv(path: str | Path, counts_per_rev: int | None = None) -> SensorLog:
    """Read a log in the CSV format above; any fault is an InputError naming the row and the column.

    counts_per_rev: for encoder columns in counts (the sensors' suite gives it).
    """
    import pandas as pd

    path = Path(path)
    f = str(path)
    try:
        size = path.stat().st_size
    except OSError as exc:
        raise InputError(f, None, f"cannot read the log ({exc.strerror or exc})") from None
    if not path.is_file():
        raise InputError(f, None, "not a regular file")
    if size > MAX_BYTES:
        raise InputError(f, None, f"{size:.3g} bytes, above the limit of {MAX_BYTES:.3g} for a log read whole (split it)")
    try:
        table = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True, nrows=MAX_ROWS + 1,
                            on_bad_lines="error", encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f, None, "not UTF-8 text") from None
    except pd.errors.EmptyDataError:
        raise InputError(f, "row 1", "empty: a CSV log starts with its header row") from None
    except pd.errors.ParserError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise InputError(f, f"row {m.group(1)}" if m else None, f"not a CSV table ({str(exc).strip()[:120]})") from None
    if len(table) > MAX_ROWS:
        raise InputError(f, f"row {MAX_ROWS + 2}", f"more than {MAX_ROWS} rows, the limit for a log read whole (split it)")
    cols = _parse_header(list(table.columns), f)
    n = len(table)
    data: dict[str, np.ndarray] = {}
    given: dict[str, np.ndarray] = {}
    for name, (i, factor, unit) in cols.items():
        text = table.iloc[:, i].to_numpy(dtype=str)
        empty = np.char.str_len(np.char.strip(text)) == 0
        values = pd.to_numeric(pd.Series(np.where(empty, "0", text)), errors="coerce").to_numpy(dtype=float)
        bad = ~empty & ~np.isfinite(values)
        if bad.any():
            r = int(np.argmax(bad))
            raise InputError(f, f"row {r + 2}, column {table.columns[i]}", f"{str(text[r])!r} is not a finite number")
        if factor is None:  # encoder counts
            if counts_per_rev is None:
                raise InputError(f, f"row 1, column {table.columns[i]}", "encoder counts need the counts per revolution "
                                 "(the --sensors suite's encoders.counts_per_rev)")
            factor = 2 * math.pi / counts_per_rev
        data[name], given[name] = np.where(empty, np.nan, values * factor), ~empty
        huge = above_limit(name, data[name])
        if huge.any():
            r = int(np.argmax(huge))
            raise InputError(f, f"row {r + 2}, column {table.columns[i]}", limit_reason(name, repr(str(text[r]).strip())))
    label = {name: table.columns[i] for name, (i, _, _) in cols.items()}
    bad_t = ~given["t"]
    if bad_t.any():
        raise InputError(f, f"row {int(np.argmax(bad_t)) + 2}, column {label['t']}", "empty: every row needs its time")
    back = np.diff(data["t"]) < 0
    if back.any():
        r = int(np.argmax(back)) + 1
        raise InputError(f, f"row {r + 2}, column {label['t']}", f"time goes back ({float(data['t'][r])!r} s after {float(data['t'][r - 1])!r} s): "
                         "rows must be in order of arrival")
    rows = {}
    for group, names in GROUPS.items():
        present = [nm for nm in names if nm in cols]
        if not present:
            continue
        filled = np.array([given[nm] for nm in present])
        partial = filled.any(axis=0) & ~filled.all(axis=0)
        if partial.any():
            r = int(np.argmax(partial))
            missing = next(nm for nm, g in zip(present, filled[:, r]) if not g)
            raise InputError(f, f"row {r + 2}, column {label[missing]}", f"empty while the other {group} cells of the row are given")
        rows[group] = filled.all(axis=0)
    has_theta = "fix_theta" in cols
    if has_theta:
        theta_given = given["fix_theta"]
        odd = rows["fix"] & ~theta_given
        if odd.any() and theta_given[rows["fix"]].any():
            r = int(np.argmax(odd))
            raise InputError(f, f"row {r + 2}, column {label['fix_theta']}", "empty while other fixes carry a heading")
    if n == 0:
        raise InputError(f, "row 2", "no data rows after the header")

    def stream(group: str, names: tuple[str, ...]) -> Stream:
        m = rows[group]
        t = data["t"][m]
        same = np.diff(t) <= 0
        if same.any():
            r = int(np.flatnonzero(m)[int(np.argmax(same)) + 1])
            raise InputError(f, f"row {r + 2}, column {label['t']}", f"a second {group} reading at {float(t[np.argmax(same)])!r} s: a stream's "
                             "times must increase strictly")
        return Stream(t, np.column_stack([data[nm][m] for nm in names]) if names else np.zeros((t.size, 0)))

    enc, gyro = stream("encoders", GROUPS["encoders"]), stream("gyro", GROUPS["gyro"])
    for group, s in (("encoders", enc), ("gyro", gyro)):
        if s.n < 2:
            raise InputError(f, f"row 1, column {label[GROUPS[group][0]]}", f"{s.n} {group} reading(s): replay needs at least two")
    fm = rows["fix"]
    fix_vals = np.column_stack([data["fix_x"][fm], data["fix_y"][fm],
                                data["fix_theta"][fm] if has_theta else np.full(int(fm.sum()), np.nan)])
    fix_time, arrival = data["fix_time"][fm], data["t"][fm]
    late = fix_time > arrival
    if late.any():
        r = int(np.flatnonzero(fm)[int(np.argmax(late))])
        raise InputError(f, f"row {r + 2}, column {label['fix_time']}", f"the fix describes {float(fix_time[np.argmax(late)])!r} s, after "
                         f"it arrived at {float(arrival[np.argmax(late)])!r} s")
    # Fixes may arrive out of the order they were measured in, but two never describe one time.
    by_time = np.argsort(fix_time, kind="stable")
    twice = np.diff(fix_time[by_time]) == 0
    if twice.any():
        i = int(by_time[int(np.argmax(twice)) + 1])
        r = int(np.flatnonzero(fm)[i])
        raise InputError(f, f"row {r + 2}, column {label['fix_time']}", f"a second fix describing {float(fix_time[i])!r} s: "
                         "no two fixes may describe the same time")
    fixes = Stream(arrival, fix_vals)
    # A group whose columns are there but empty in every row has no readings: as if absent.
    torque = stream("torque", GROUPS["torque"]) if "torque" in rows and rows["torque"].any() else None
    truth = stream("truth", GROUPS["truth"]) if "truth" in rows and rows["truth"].any() else None
    return SensorLog(enc, gyro, fixes, fix_time, torque, truth, f, {"format": "csv"})


def _cell(v: float) -> str:
    """The shortest text that reads back to the same double ('' for NaN: no reading)."""
    return "" if v != v else repr(float(v))


def csv_text(log: SensorLog) -> str:
    """The log in the CSV format, one row per distinct time of any stream, every value exact."""
    names = ["t", "enc_R", "enc_L", "gyro", "fix_time", "fix_x", "fix_y"] + (["fix_theta"] if log.fix_heading else [])
    if log.torque is not None:
        names += ["tau_R", "tau_L"]
    if log.truth is not None:
        names += ["true_x", "true_y", "true_theta"]
    times = np.unique(np.concatenate([s.t for s in (log.encoders, log.gyro, log.fixes, log.torque, log.truth) if s is not None]))
    col = {nm: np.full(times.size, np.nan) for nm in names[1:]}

    def put(s: Stream | None, cols: list[str], extra: dict | None = None) -> None:
        if s is None:
            return
        idx = np.searchsorted(times, s.t)
        for j, nm in enumerate(cols):
            col[nm][idx] = s.values[:, j]
        for nm, v in (extra or {}).items():
            col[nm][idx] = v

    put(log.encoders, ["enc_R", "enc_L"])
    put(log.gyro, ["gyro"])
    put(log.fixes, ["fix_x", "fix_y"] + (["fix_theta"] if log.fix_heading else []), {"fix_time": log.fix_time})
    put(log.torque, ["tau_R", "tau_L"])
    put(log.truth, ["true_x", "true_y", "true_theta"])
    head = ",".join(f"{nm}[{SI[nm]}]" for nm in names)
    lines = [head]
    cols = [col[nm].tolist() for nm in names[1:]]
    for i, t in enumerate(times.tolist()):
        lines.append(",".join([repr(t), *(_cell(c[i]) for c in cols)]))
    return "\n".join(lines) + "\n"


def write_csv(log: SensorLog, path: str | Path) -> None:
    Path(path).write_text(csv_text(log))


def from_frames(t: np.ndarray, frames: np.ndarray, latency: int, heading: bool, truth: np.ndarray | None = None,
                torque: np.ndarray | None = None, source: str = "") -> SensorLog:
    """The log of a run's raw frames (estimator.firmware.FRAME, one a sample at t = k dt): the
    encoder angles and gyro of every sample, each valid fix with the time it describes, L
    samples before its arrival (t_k - L dt), and the truth and the commanded torques if given."""
    t = np.asarray(t, dtype=float)
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    k = np.arange(t.size)
    valid = frames[6] == 1
    fix_vals = frames[3:6, valid].T.copy()
    if not heading:
        fix_vals[:, 2] = np.nan
    return SensorLog(Stream(t, frames[0:2].T.copy()), Stream(t, frames[2:3].T.copy()), Stream(t[valid], fix_vals),
                     (k[valid] - latency) * dt, None if torque is None else Stream(t, np.asarray(torque).T.copy()),
                     None if truth is None else Stream(t, np.asarray(truth).T.copy()), source, {"format": "csv"})
