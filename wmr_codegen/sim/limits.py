"""How big a run may be: sample counts and a memory estimate, checked before the run.

A run holds its whole time series in memory (the sampled mode is one CasADi
`mapaccum` call over the horizon), so `--duration 1e9` asked for terabytes and
`--rate 1e-9` for no sample at all. Every command that runs a scenario checks
its size here first and refuses with an InputError naming the option or key.
The limits and their reasons are in docs/DECISIONS.md, "Input limits".
"""
from __future__ import annotations

import math
import operator
import os
from collections.abc import Callable
from dataclasses import dataclass

from wmr_codegen.errors import InputError

# 10^7 samples: 2.8 h of simulated time at 1 kHz. One mapaccum call over more is
# minutes of wall time and gigabytes, even with the smallest network.
MAX_SAMPLES = 10_000_000
# A run may use at most this share of the memory the kernel reports available.
MEMORY_FRACTION = 0.5
# When the available memory cannot be read (not Linux): 4 GiB.
FALLBACK_MEMORY_BYTES = 4 << 30
# The continuous mode's output grid (simulate_continuous's output_dt).
CONTINUOUS_OUTPUT_DT = 0.01
# Per sample, beyond the arrays: the CSV row as text (22 columns of up to 16
# characters, held twice while the file is assembled) and Python overhead.
_CSV_BYTES_PER_SAMPLE = 2 * 22 * 16 + 200
# CasADi's mapaccum over the horizon needs memory per sample in proportion to the
# work vector of one controller step (sz_w, in doubles), and in steps rather than
# smoothly. The peak resident size of `simulate` measured 3.1 GB for hidden = 20
# at 1.6e5 samples and 10 GB for hidden = 1000 at 1.6e4 samples, that is at most
# 26 x 8 x sz_w bytes a sample; 28 leaves a margin (docs/DECISIONS.md, "Input limits").
MAPACCUM_WORK_FACTOR = 28
# A seed needs at most 64 bits (as rbf.seed of the controller).
MAX_SEED = 2**64 - 1


@dataclass(frozen=True)
class Source:
    """Where a number came from, for the error: a file (or "command line") and a key."""

    file: str
    key: str


def finite_option(value: float | None, option: str, *, positive: bool = False, nonnegative: bool = False) -> float | None:
    """A command-line number: finite, and positive or non-negative if asked. None passes."""
    if value is None:
        return None
    if not math.isfinite(value):
        raise InputError("command line", option, f"must be a finite number (got {value})")
    if positive and not value > 0:
        raise InputError("command line", option, f"must be positive (got {value})")
    if nonnegative and not value >= 0:
        raise InputError("command line", option, f"must not be negative (got {value})")
    return value


def seed_option(value: object, file: str, key: str) -> int | None:
    """A seed of the sensor noise: a whole number 0 ... MAX_SEED (numpy refuses a negative
    one, but only once there is noise to draw). None passes."""
    if value is None:
        return None
    try:
        seed = operator.index(value)  # int and numpy integers, not 2.0 or "3"
    except TypeError:
        seed = None
    if isinstance(value, bool) or seed is None or not 0 <= seed <= MAX_SEED:
        raise InputError(file, key, f"must be a whole number from 0 to 2**64 - 1 (got {value!r})")
    return seed


def sample_count(duration: float, rate: float, mode: str = "sampled") -> float:
    """Samples a run keeps: round(duration x rate) in the sampled modes, one per output step
    plus the initial state in the continuous mode. A float, so that overflow is inf, not an error."""
    if mode == "continuous":
        return math.floor(duration / CONTINUOUS_OUTPUT_DT + 1e-9) + 1.0
    n = duration * rate
    return float(round(n)) if math.isfinite(n) else math.inf


def bytes_per_sample(n_sigma: int, n_mem: int, n_diag: int, step_work: int = 0) -> int:
    """Memory one sample costs, in bytes: the closed-loop output row (state 5, torque 2,
    applied torque 2, diag, adaptive gains 2 + 2 n_sigma) held twice (CasADi's result and
    its numpy copy), the carried state (5 + n_mem), the time, the CSV rows, and for a
    run through CasADi's mapaccum MAPACCUM_WORK_FACTOR x the step's work vector
    (`step_work` = Controller.step.sz_w(); 0 for the continuous mode)."""
    row = 5 + 2 + 2 + n_diag + 2 + 2 * n_sigma
    return 8 * (2 * row + 5 + n_mem + 1 + 22 + MAPACCUM_WORK_FACTOR * step_work) + _CSV_BYTES_PER_SAMPLE


def available_memory() -> int | None:
    """MemAvailable of /proc/meminfo in bytes, or None where there is none."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        return None


def memory_budget() -> int:
    """Bytes a run may hold: MEMORY_FRACTION of the available memory (or the fallback)."""
    avail = available_memory()
    return int((avail if avail else FALLBACK_MEMORY_BYTES) * MEMORY_FRACTION)


def blame(duration: Source, rate: Source | None) -> Source:
    """The option to name: the rate if it alone came from the command line, else the duration."""
    if rate is not None and rate.file == "command line" and duration.file != "command line":
        return rate
    return duration


def culprit(
    duration: float, rate: float, duration_from: Source, rate_from: Source, nominal: tuple[float, float],
    fits: Callable[[float], bool],
) -> Source:
    """Which of duration and rate to blame for a sample count that does not fit: the one that
    alone, with the other at its nominal value (nominal = (duration, rate)), still does not;
    when both or neither alone do, as `blame` says."""
    duration_fits, rate_fits = fits(sample_count(duration, nominal[1])), fits(sample_count(nominal[0], rate))
    if duration_fits != rate_fits:
        return duration_from if rate_fits else rate_from
    return blame(duration_from, rate_from)


def _in_range(n: float) -> bool:
    return 1 <= n <= MAX_SAMPLES


def check_sample_count(
    duration: float, rate: float, mode: str, duration_from: Source, rate_from: Source,
    nominal: tuple[float, float] | None = None,
) -> int:
    """Refuse a run with no sample, or with more than MAX_SAMPLES; return the count.

    nominal = (the scenario's own duration, the default rate): the option named is
    then the one that alone, with the other at its nominal value, is out of range
    (a bad --rate is not blamed on a good --duration); else as `blame` says.
    """
    n = sample_count(duration, rate, mode)
    rate_src = None if mode == "continuous" else rate_from
    what = (
        f"{duration:g} s on a {CONTINUOUS_OUTPUT_DT:g} s output grid" if mode == "continuous"
        else f"{duration:g} s at {rate:g} Hz"
    )
    src = blame(duration_from, rate_src)
    if nominal is not None and rate_src is not None and not _in_range(n):
        src = culprit(duration, rate, duration_from, rate_from, nominal, _in_range)
    if n < 1:
        raise InputError(src.file, src.key, f"{what} is {duration * rate:.3g} samples; a run needs at least 1")
    if n > MAX_SAMPLES:
        raise InputError(src.file, src.key, f"{what} is {n:.3g} samples, above the limit of {MAX_SAMPLES:.0e}")
    return int(n)


def check_memory(
    samples: int, n_sigma: int, n_mem: int, n_diag: int, source: Source, budget: int | None = None, step_work: int = 0
) -> int:
    """Refuse a run whose estimated memory exceeds the budget; return the estimate in bytes."""
    per = bytes_per_sample(n_sigma, n_mem, n_diag, step_work)
    need = samples * per
    budget = memory_budget() if budget is None else budget
    if need > budget:
        raise InputError(
            source.file, source.key,
            f"{samples} samples of {per} bytes need about "
            f"{need / 2**30:.3g} GiB, more than the {budget / 2**30:.3g} GiB this run may use "
            f"({MEMORY_FRACTION:.0%} of the available memory); shorten the run or lower the rate",
        )
    return need
