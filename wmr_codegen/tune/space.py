"""The search space of `tune`: which knobs move, over which ranges, in the robot's own units.

Each searched knob has a log-uniform range in the unit of its normalized key (controller/scales.py:
a torque as a share of the torque scale T, a gain as a share of T/Omega, a speed as a share of the
top speed Omega) or, for the bandwidths and the task's metres that carry over between robots, in
its own unit. So the same ranges serve the 25 kg robot and the 128 kg AGV. A point of the space is
resolved on the robot into the absolute configuration the loop runs (its knobs at run time), and
the tuned file is written in the robot's units, like the packaged default.

The structure (which terms exist) is not searched: the search runs on the start configuration's
structure completed with every term of the packaged default's (`complete_structure`), since each
structure is a compiled loop; a term the start lacks enters at the geometric middle of its range.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from wmr_codegen.controller.config import ControllerConfig, load_config
from wmr_codegen.controller.scales import RULES


@dataclass(frozen=True)
class Dimension:
    """One searched number: a knob (both wheels alike for the vectors) over [low, high], log-uniform."""

    knob: str  # a field of ControllerConfig and a row of controller.knobs.KNOBS
    low: float
    high: float
    rel: bool  # the range is in the unit of the knob's normalized key (knob + "_rel")

    @property
    def key(self) -> str:
        return f"{self.knob}_rel" if self.rel else self.knob

    def middle(self) -> float:
        return math.sqrt(self.low * self.high)

    def clamp(self, value: float) -> float:
        return min(max(value, self.low), self.high)


# The ranges: about a decade around the values that worked on Table 1 (docs/DECISIONS.md, the smooth configuration, and
# "Any robot"), wide enough for the paper's printed values and for the heavy robots.
SPACE: tuple[Dimension, ...] = (
    Dimension("Lambda", 0.5, 40.0, False),  # 1/s
    Dimension("psi", 0.01, 2.0, False),  # m
    Dimension("slip_gain", 5.0, 2000.0, False),  # 1/s^2
    Dimension("H", 0.005, 2.0, False),
    Dimension("K", 0.005, 1.0, True),  # x T/Omega^alpha
    Dimension("P", 0.05, 10.0, True),  # x T/Omega per second
    Dimension("kappa", 0.001, 0.2, True),  # x Omega
    Dimension("gamma_hat_0", 0.02, 0.46, True),  # x T, at most gamma_hat_max
    Dimension("sample_gain", 0.002, 0.2, False),
    Dimension("layer_gain_max", 0.2, 30.0, True),  # x T/Omega
    Dimension("damping", 0.5, 60.0, False),  # 1/s
    Dimension("damping_max", 0.05, 0.5, True),  # x T
    Dimension("torque_filter", 20.0, 1000.0, False),  # rad/s
    Dimension("Q", 0.001, 2.0, True),  # x T/Omega per second
)
BY_KNOB = {d.knob: d for d in SPACE}


def dimensions(names: tuple[str, ...] | None = None) -> tuple[Dimension, ...]:
    """The searched dimensions, all of SPACE or the named ones."""
    if names is None:
        return SPACE
    unknown = sorted(set(names) - set(BY_KNOB))
    if unknown:
        from wmr_codegen.errors import InputError

        raise InputError("command line", "--knobs", f"unknown knob(s) {', '.join(unknown)}; searchable: {', '.join(BY_KNOB)}")
    return tuple(d for d in SPACE if d.knob in names)


def _scalar(v) -> float:
    return float(v[0]) if isinstance(v, (tuple, list)) else float(v)


def start_point(start: ControllerConfig, scales, alpha: float, dims: tuple[Dimension, ...]) -> dict[str, float]:
    """The start configuration's value of each dimension in the dimension's unit, clamped to its range;
    a term the start lacks (0) starts at the middle of its range."""
    rel = dict(start.relative)
    out = {}
    for d in dims:
        if d.rel and d.key in rel:
            v = _scalar(rel[d.key])
        else:
            v = _scalar(getattr(start, d.knob))
            if d.rel and v > 0:
                v /= _unit(d, scales, alpha)
        out[d.knob] = d.clamp(v) if v > 0 else d.middle()
    return out


def _unit(d: Dimension, scales, alpha: float) -> float:
    kind = RULES[d.key][1]
    u = scales.unit(kind, alpha)
    return float(u if not hasattr(u, "__len__") else u[0])


def complete_structure(start: ControllerConfig) -> ControllerConfig:
    """The start with every term of the packaged default that it lacks: the default's structural
    fields (h at the target, the dead zone and projections, the wheel-speed bound as a share of the
    robot's top speed, the scales), and each searched term turned on. Searched numbers keep the
    start's values where it has them (they are then set by the search anyway)."""
    default = load_config()
    rel = dict(start.relative)
    changes: dict = {}
    for name in ("h_at", "dead_zone"):
        if getattr(start, name) != getattr(default, name):
            changes[name] = getattr(default, name)
    drel = dict(default.relative)
    for field_name in ("Gamma_hat_max", "slip_max"):
        if getattr(start, field_name) <= 0:
            changes[field_name] = getattr(default, field_name)
    for key in ("gamma_hat_max_rel", "W_max_rel", "v_max_rel", "inertia_rate"):
        field_name = RULES[key][0] if key in RULES else None
        if key not in rel and (field_name is None or getattr(start, field_name) <= 0):
            rel[key] = drel[key]
    cfg = dataclasses.replace(start, relative=tuple(rel.items()), **changes)
    return cfg


def point_config(structure: ControllerConfig, point: dict[str, float], dims: tuple[Dimension, ...]) -> ControllerConfig:
    """The configuration (in the robot's units where the range is) of one point of the space."""
    rel = dict(structure.relative)
    absolute: dict = {}
    for d in dims:
        v = float(point[d.knob])
        value = (v, v) if d.knob in ("Lambda", "K") else v
        if d.rel:
            absolute.pop(d.knob, None)
            rel[d.key] = value
        else:
            rel.pop(f"{d.knob}_rel", None)
            absolute[d.knob] = value
    return dataclasses.replace(structure, relative=tuple(rel.items()), **absolute)


def on_robot(cfg: ControllerConfig, model) -> tuple[ControllerConfig, ControllerConfig]:
    """(the point's file configuration, its absolute configuration on `model`), with gamma_hat(0)
    lowered to its projection bound where the point asks for more (the bound is not searched)."""
    from wmr_codegen.controller.robot import for_robot, scales_of

    rel = dict(cfg.relative)
    if "gamma_hat_0_rel" in rel:
        scales = scales_of(cfg, model)
        cap = rel["gamma_hat_max_rel"] * scales.torque if "gamma_hat_max_rel" in rel else cfg.gamma_hat_max
        if cap > 0 and rel["gamma_hat_0_rel"] * scales.torque > cap:
            rel["gamma_hat_0_rel"] = cap / scales.torque * (1 - 1e-12)
            cfg = dataclasses.replace(cfg, relative=tuple(rel.items()))
    return cfg, for_robot(cfg, model)
