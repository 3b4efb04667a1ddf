"""Sensor suites: what the robot's firmware measures, as a TOML file.

kind = "ideal": the plant's state, exactly (the paper's assumption and the default).
kind = "raw": what a robot has instead:
- wheel encoders: quantised wheel angles, `counts_per_rev` counts a revolution;
- a gyro: the true yaw rate plus a constant bias, a bias random walk and white noise of
  a given density (per sample: density / sqrt(dt));
- absolute pose fixes: every 1/rate s, the pose of `latency` s ago with Gaussian noise on
  the position (and on the heading, unless heading_sigma = 0), each lost with probability
  `dropout`;
- optionally, the faults real fixes have (a [faults] table, FAULT_KEYS): outages, in which no
  fix arrives (from `outage_start` for `outage_length` s, again every `outage_period` s unless
  it is 0), and outliers (with probability `outlier_probability` a fix is displaced by
  `outlier_size` m in a uniformly random direction: multipath, a wrong lidar match).
Every number is SI, and every key of a raw suite is required (KEYS): 0 is written, never
implied. A suite without a [faults] table has fault-free fixes; one with it states all five
numbers (docs/DECISIONS.md, "Faults of the fixes"). Packaged suites: ideal, lab (motion
capture) and field (lidar or RTK).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wmr_codegen.errors import InputError
from wmr_codegen.tomlio import check_keys, number, read_toml, table

BUILTIN = ("ideal", "lab", "field", "field-dual")
# What the firmware makes of raw sensors (sim.loop.definition); the first is the default.
ESTIMATORS = ("ekf", "cv", "hold")
# Physical bounds, far beyond any robot, that keep every derived figure finite.
MAX_CPR = 1 << 24
MAX_RATE = 1e6  # Hz
MAX_LATENCY = 1.0  # s
# The fix latency in samples of the control rate is the length of the delay lines that are
# compiled into the loop (the sensors' true poses, the estimator's inputs and output poses):
# the compile time grows faster than linearly with it (about 25 s at 250 samples, 200 s at
# 1000 on this 2-core machine). 500 holds ten fixes in flight at 20 Hz and 1 kHz.
MAX_DELAY_SAMPLES = 500
MAX_SIGMA = 1e3
# The suite's numbers that are run-time inputs of the loop (theta, and the gyro's initial bias),
# by (table, key) of the TOML -> field: a sweep may vary them per run ([vary.sensors]). The
# latency (the delay line's length) and whether the fixes carry a heading are compiled in.
RUNTIME = {("encoders", "counts_per_rev"): "counts_per_rev", ("gyro", "noise_density"): "gyro_noise_density",
           ("gyro", "bias"): "gyro_bias", ("gyro", "bias_walk"): "gyro_bias_walk", ("fixes", "rate"): "fix_rate",
           ("fixes", "position_sigma"): "fix_position_sigma", ("fixes", "heading_sigma"): "fix_heading_sigma",
           ("fixes", "dropout"): "fix_dropout"}
COMPILED = (("fixes", "latency"),)
# The keys of a raw suite, by table. Every one is required (docs/DECISIONS.md, "Input limits": a
# missing bias, latency or heading_sigma would be a perfect gyro, an instant fix or no heading fix).
KEYS = {"encoders": ("counts_per_rev",), "gyro": ("noise_density", "bias", "bias_walk"),
        "fixes": ("rate", "position_sigma", "heading_sigma", "latency", "dropout")}
# The optional [faults] table: absent, the fixes have none; present, every key is required.
FAULT_KEYS = ("outage_start", "outage_length", "outage_period", "outlier_probability", "outlier_size")
MAX_TIME = 1e7  # s: a bound on the outage times that keeps every derived figure finite


@dataclass(frozen=True)
class SensorSuite:
    """One suite; the raw fields are ignored when kind is "ideal"."""

    name: str
    kind: str = "ideal"
    counts_per_rev: int = 0
    gyro_noise_density: float = 0.0  # rad/s/sqrt(Hz)
    gyro_bias: float = 0.0  # rad/s
    gyro_bias_walk: float = 0.0  # rad/s/sqrt(s)
    fix_rate: float = 0.0  # Hz
    fix_position_sigma: float = 0.0  # m
    fix_heading_sigma: float = 0.0  # rad, 0 = no heading in the fixes
    fix_latency: float = 0.0  # s
    fix_dropout: float = 0.0  # probability
    # faults of the fixes (the [faults] table; all 0 = none)
    outage_start: float = 0.0  # s: the first outage begins (no fix arrives in it)
    outage_length: float = 0.0  # s: how long each outage lasts; 0 = no outages
    outage_period: float = 0.0  # s: an outage begins again every period; 0 = only once
    outlier_probability: float = 0.0  # probability that a fix is an outlier
    outlier_size: float = 0.0  # m: how far an outlier is displaced, in a uniformly random direction
    source: str = ""

    @property
    def has_faults(self) -> bool:
        return any((self.outage_length, self.outlier_probability))

    @property
    def ideal(self) -> bool:
        return self.kind == "ideal"

    def latency_samples(self, rate: float) -> int:
        """The fix latency in whole samples (compiled into the loop as its delay lines), at most
        MAX_DELAY_SAMPLES."""
        n = int(round(self.fix_latency * rate))
        if n > MAX_DELAY_SAMPLES:
            raise InputError(self.source or self.name, "fixes.latency",
                             f"{self.fix_latency:g} s at the control rate of {rate:g} Hz is {n} samples of delay, above the "
                             f"limit of {MAX_DELAY_SAMPLES} (the delay lines are compiled into the loop); lower the latency or the rate")
        return n

    def fix_period_samples(self, rate: float) -> int:
        """Samples between two fixes (at least 1)."""
        return max(1, int(round(rate / self.fix_rate)))

    def structure(self) -> dict:
        """What the compiled loop depends on (the rest are run-time inputs)."""
        return {"kind": self.kind, "fix_latency": self.fix_latency, "heading_fix": self.fix_heading_sigma > 0}

    def with_values(self, values: dict[str, float]) -> "SensorSuite":
        """The suite with some run-time numbers changed (RUNTIME's fields); the structure must stay.
        counts_per_rev is rounded to a whole count (numpy's rint: half to even)."""
        import dataclasses

        if "counts_per_rev" in values:
            values = {**values, "counts_per_rev": int(np.rint(values["counts_per_rev"]))}
        out = dataclasses.replace(self, **{k: (v if k == "counts_per_rev" else float(v)) for k, v in values.items()})
        if out.structure() != self.structure():
            raise ValueError(f"changing {sorted(values)} changes what the loop compiles in: {out.structure()} vs {self.structure()}")
        return out

    def to_toml(self, comment: str = "") -> str:
        """The suite as a sensors TOML that load_suite reads back to the same numbers."""
        lines = [f"# {comment}"] if comment else []
        if self.ideal:
            return "\n".join(lines + ['kind = "ideal"']) + "\n"
        lines += ['kind = "raw"', "", "[encoders]", f"counts_per_rev = {self.counts_per_rev}", "", "[gyro]",
                  f"noise_density = {self.gyro_noise_density!r}", f"bias = {self.gyro_bias!r}", f"bias_walk = {self.gyro_bias_walk!r}",
                  "", "[fixes]", f"rate = {self.fix_rate!r}", f"position_sigma = {self.fix_position_sigma!r}",
                  f"heading_sigma = {self.fix_heading_sigma!r}", f"latency = {self.fix_latency!r}", f"dropout = {self.fix_dropout!r}",
                  "", "[faults]", *(f"{k} = {getattr(self, k)!r}" for k in FAULT_KEYS)]
        return "\n".join(lines) + "\n"


def data_path(name: str) -> Path:
    return Path(__file__).resolve().parents[1] / "data" / "sensors" / f"{name}.toml"


def load_suite(name_or_path: str | Path | None = None) -> SensorSuite:
    """A packaged suite by name (ideal, lab, field) or a TOML file; None is ideal."""
    text = "ideal" if name_or_path is None else str(name_or_path)
    path = data_path(text) if text in BUILTIN else Path(text)
    f = str(path)
    t = read_toml(path)
    check_keys(t, ("kind", "encoders", "gyro", "fixes", "faults"), f, required=("kind",))
    kind = t["kind"]
    if kind not in ("ideal", "raw"):
        raise InputError(f, "kind", f"must be 'ideal' or 'raw' (got {kind!r})")
    name = path.stem
    if kind == "ideal":
        extra = [k for k in t if k != "kind"]
        if extra:
            raise InputError(f, extra[0], "an ideal suite has no sensors to describe (remove it, or set kind = 'raw')")
        return SensorSuite(name, source=f)
    check_keys(t, ("kind", "encoders", "gyro", "fixes", "faults"), f, required=("encoders", "gyro", "fixes"))
    groups = {}
    for group, keys in KEYS.items():  # every key is required: a missing one is never a silent 0
        groups[group] = table(t[group], f, group, keys)
        check_keys(groups[group], keys, f, prefix=f"{group}.", required=keys)
    enc, gyro, fixes = groups["encoders"], groups["gyro"], groups["fixes"]
    cpr = counts_per_rev(enc["counts_per_rev"], f, "encoders.counts_per_rev")
    dropout = number(fixes["dropout"], f, "fixes.dropout", nonnegative=True)
    if dropout >= 1:
        raise InputError(f, "fixes.dropout", f"must be below 1: a suite whose every fix is lost has no fixes (got {dropout!r})")
    faults = _faults(t["faults"], f, dropout) if "faults" in t else {}
    return SensorSuite(
        name, "raw", cpr,
        gyro_noise_density=number(gyro["noise_density"], f, "gyro.noise_density", nonnegative=True, bound=MAX_SIGMA),
        gyro_bias=number(gyro["bias"], f, "gyro.bias", bound=MAX_SIGMA),
        gyro_bias_walk=number(gyro["bias_walk"], f, "gyro.bias_walk", nonnegative=True, bound=MAX_SIGMA),
        fix_rate=number(fixes["rate"], f, "fixes.rate", positive=True, bound=MAX_RATE),
        fix_position_sigma=number(fixes["position_sigma"], f, "fixes.position_sigma", nonnegative=True, bound=MAX_SIGMA),
        fix_heading_sigma=number(fixes["heading_sigma"], f, "fixes.heading_sigma", nonnegative=True, bound=math.pi),
        fix_latency=number(fixes["latency"], f, "fixes.latency", nonnegative=True, bound=MAX_LATENCY),
        fix_dropout=dropout, source=f, **faults,
    )


def _faults(value: object, f: str, dropout: float) -> dict[str, float]:
    """The [faults] table: every key of FAULT_KEYS, checked."""
    t = table(value, f, "faults", FAULT_KEYS)
    check_keys(t, FAULT_KEYS, f, prefix="faults.", required=FAULT_KEYS)
    out = {k: number(t[k], f, f"faults.{k}", nonnegative=True, bound=MAX_TIME if k.startswith("outage") else MAX_SIGMA)
           for k in FAULT_KEYS}
    if 0 < out["outage_period"] <= out["outage_length"]:
        raise InputError(f, "faults.outage_period", f"must exceed outage_length ({out['outage_length']!r} s), or be 0 for one "
                         f"outage: outages that overlap leave no fix at all (got {out['outage_period']!r})")
    p = out["outlier_probability"]
    if p >= 1 or p + dropout > 1:
        raise InputError(f, "faults.outlier_probability", f"must be below 1 and at most 1 - fixes.dropout ({1 - dropout!r}): a fix "
                         f"is lost or an outlier, not both (got {p!r})")
    return out


def counts_per_rev(value: object, file: str, key: str) -> int:
    """The encoders' counts per revolution: a whole number from 1 to MAX_CPR. A TOML integer or a
    float with a whole value (4096.0) is one; 4096.5, a bool or a string is refused. The one rule of
    a sensors TOML and of a sweep's [vary.sensors.encoders] (each end of a range; a run's draw from
    a range of whole numbers is rounded to the nearest whole count, so it stays inside it)."""
    whole = (isinstance(value, int) and not isinstance(value, bool)) or (
        isinstance(value, float) and math.isfinite(value) and value.is_integer())
    if not whole or not 1 <= value <= MAX_CPR:
        raise InputError(file, key, f"must be a whole number of counts from 1 to {MAX_CPR} (got {value!r})")
    return int(value)


def estimator_for(suite: SensorSuite, estimator: str | None, file: str, key: str) -> str:
    """The firmware's estimator on `suite`: ESTIMATORS[0] ("ekf") when not given. The ideal suite
    gives the controller the exact state and runs no estimator, so one given with it would be
    ignored: it is refused, naming `file` and `key` (the command line's option, or an API keyword)."""
    if estimator is None:
        return ESTIMATORS[0]
    if estimator not in ESTIMATORS:
        raise InputError(file, key, f"must be {', '.join(map(repr, ESTIMATORS))} (got {estimator!r})")
    if suite.ideal:
        raise InputError(file, key, f"applies to raw sensors only (lab, field or a raw sensors TOML); the ideal suite "
                         f"{suite.name!r} gives the controller the exact state and runs no estimator")
    return estimator
