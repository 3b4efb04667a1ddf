"""A swept input's distribution in a sweep spec: a fixed value, a uniform range or a Gaussian.

The spec's keys give one (a number, [lo, hi] or {normal = [mean, std]}); `ppf` maps a coordinate
of the seeded design in [0, 1) to the run's value.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from wmr_codegen.errors import InputError
from wmr_codegen.sim.scenario import MAX_MAGNITUDE
from wmr_codegen.tomlio import check_keys, number

# A Gaussian's draws reach its mean +- 7.1 std: the design's coordinates are clipped to 1e-12.
_GAUSS_REACH = 7.1


@dataclass(frozen=True)
class Dist:
    """A fixed value, a uniform range or a Gaussian; `ppf` maps a design coordinate in [0, 1)."""

    kind: str  # fixed | uniform | normal
    a: float
    b: float = 0.0

    @property
    def swept(self) -> bool:
        return self.kind != "fixed"

    def ppf(self, u: np.ndarray) -> np.ndarray:
        if self.kind == "fixed":
            return np.full(np.shape(u), self.a)
        if self.kind == "uniform":
            return self.a + (self.b - self.a) * u
        from scipy.stats import norm

        return self.a + self.b * norm.ppf(u)

    def describe(self) -> str:
        return {"fixed": f"{self.a:g}", "uniform": f"uniform [{self.a:g}, {self.b:g}]", "normal": f"normal(mean {self.a:g}, std {self.b:g})"}[self.kind]

    def to_json(self) -> Any:
        return self.a if self.kind == "fixed" else [self.a, self.b] if self.kind == "uniform" else {"normal": [self.a, self.b]}



def _dist(value: Any, file: str, key: str, *, nonnegative: bool = False, positive: bool = False) -> Dist:
    """Every value a run can draw is finite and at most MAX_MAGNITUDE, the scenario's bound
    (a Gaussian reaches its mean +- 7.1 std: the design's coordinates are clipped to 1e-12)."""
    if isinstance(value, list):
        if len(value) != 2:
            raise InputError(file, key, f"a range is [lo, hi] (got {value!r})")
        lo, hi = (number(v, file, key, nonnegative=nonnegative, positive=positive, bound=MAX_MAGNITUDE) for v in value)
        if not lo <= hi:
            raise InputError(file, key, f"range [lo, hi] needs lo <= hi (got {value!r})")
        return Dist("uniform", lo, hi) if lo < hi else Dist("fixed", lo)
    if isinstance(value, dict):
        check_keys(value, ("normal",), file, prefix=f"{key}.", required=("normal",))
        v = value["normal"]
        if not isinstance(v, list) or len(v) != 2:
            raise InputError(file, f"{key}.normal", f"is [mean, std] (got {v!r})")
        mean = number(v[0], file, f"{key}.normal", bound=MAX_MAGNITUDE)
        std = number(v[1], file, f"{key}.normal", nonnegative=True, bound=MAX_MAGNITUDE)
        if nonnegative or positive:
            raise InputError(file, key, "must not be negative, so a Gaussian is not allowed; give a range")
        if abs(mean) + _GAUSS_REACH * std > MAX_MAGNITUDE:
            raise InputError(file, f"{key}.normal", f"reaches {abs(mean) + _GAUSS_REACH * std:g}, above {MAX_MAGNITUDE:g}")
        return Dist("normal", mean, std) if std > 0 else Dist("fixed", mean)
    return Dist("fixed", number(value, file, key, nonnegative=nonnegative, positive=positive, bound=MAX_MAGNITUDE))


def timing_tau_max(spec: dict, scenario_tau_max: float) -> float:
    """The actuator limit a spec's path is timed against (sim.scenario.time_scenario): the lowest a run gets
    (vary.tau_max; 0, no limit, only if every run has none), so that every run's limit allows the path's
    accelerations, and the one reference is shared by every run; without vary.tau_max, the scenario's."""
    given = spec.get("factors", {}).get("tau_max")
    if given is None:
        return scenario_tau_max
    positive = [float(v) for v in (given if isinstance(given, list) else [given]) if float(v) > 0]
    return min(positive) if positive else 0.0
