"""The controller's numbers that a compiled closed loop can take at run time (the knobs).

A knob is a field of ControllerConfig whose value enters the sampled step of Fig. 6 as a number
only: a gain, a rate, a layer width, a bound. Built with knobs, the step takes their values as one
more input (the loop puts them in theta, like the plant parameters), so one compiled loop serves
every value; what a knob turns on stays compiled in: a knob whose 0 means "no such term" (the
damping, the torque filter, a projection bound) keeps the term, and its run-time value must stay
positive. Everything else of a configuration (the law, which terms exist, the network's size and
centres, the exponent alpha, the wheel-speed bound v_max, the guard) is its structure: a loop
serves only configurations of its own structure (`structure_key`).

Initial values (Gamma_hat(0), gamma_hat(0)) are knobs of the lane's initial state, not of the
graph: `initial_memory` writes them. The exported C keeps every number a constant.
"""
from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

import numpy as np

from wmr_codegen.controller.config import ControllerConfig


@dataclass(frozen=True)
class Knob:
    """One run-time number of the step: the config field, its TOML section, its length, what 0 means."""

    field: str
    section: str
    size: int = 1
    off_at_zero: bool = False  # 0 removes the term (compiled in): a run-time value must then stay > 0
    initial: bool = False  # an initial value of the memory, not a number of the graph


# The table is the one place to extend: a new number of the step that the laws read through
# `Numbers` becomes a run-time input by adding its row.
KNOBS: dict[str, Knob] = {k.field: k for k in (
    Knob("Lambda", "kinematic", 2),
    Knob("H", "kinematic"),
    Knob("psi", "kinematic", off_at_zero=True),
    Knob("slip_gain", "kinematic", off_at_zero=True),
    Knob("slip_max", "kinematic", off_at_zero=True),
    Knob("Gamma_hat_0", "kinematic", initial=True),
    Knob("Gamma_hat_max", "adaptation", off_at_zero=True),
    Knob("K", "dynamic", 2),
    Knob("P", "dynamic"),
    Knob("kappa", "dynamic"),
    Knob("gamma_hat_0", "dynamic", initial=True),
    Knob("gamma_hat_max", "adaptation", off_at_zero=True),
    Knob("sample_gain", "dynamic", off_at_zero=True),
    Knob("layer_gain_max", "dynamic", off_at_zero=True),
    Knob("damping", "dynamic", off_at_zero=True),
    Knob("damping_max", "dynamic", off_at_zero=True),
    Knob("torque_filter", "dynamic", off_at_zero=True),
    Knob("Q", "rbf"),
    Knob("W_max", "adaptation", off_at_zero=True),
)}


def check_names(names) -> tuple[str, ...]:
    """The knob names, known and each once, in the table's order (so that the layout is canonical)."""
    unknown = sorted(set(names) - set(KNOBS))
    if unknown:
        raise ValueError(f"not run-time knobs of the controller: {', '.join(unknown)} (knobs: {', '.join(KNOBS)})")
    return tuple(k for k in KNOBS if k in set(names))


def graph_knobs(names) -> tuple[str, ...]:
    """The knobs among `names` that are inputs of the step (the initial values are not)."""
    return tuple(k for k in check_names(names) if not KNOBS[k].initial)


def n_values(names) -> int:
    """Length of the step's knob input for these names."""
    return sum(KNOBS[k].size for k in graph_knobs(names))


def values(cfg: ControllerConfig, names) -> np.ndarray:
    """The knob input of the step for an absolute configuration, in the layout of `graph_knobs`."""
    out: list[float] = []
    for k in graph_knobs(names):
        v = getattr(cfg, k)
        out += [float(x) for x in v] if KNOBS[k].size > 1 else [float(v)]
    return np.array(out, dtype=float)


def structure_key(cfg: ControllerConfig, names) -> dict:
    """What a loop built with these knobs compiles in of cfg: every other field, and for each knob
    whose 0 removes a term whether the term is there. Two configurations with the same key run on
    the same loop."""
    d = json.loads(json.dumps(cfg.to_dict(), sort_keys=True))
    for k in check_names(names):
        v = getattr(cfg, k)
        d[k] = {"run-time": True, **({"on": bool(np.all(np.asarray(v) > 0))} if KNOBS[k].off_at_zero else {})}
    return {"config": d, "knobs": list(check_names(names))}


def same_structure(a: ControllerConfig, b: ControllerConfig, names) -> bool:
    return structure_key(a, names) == structure_key(b, names)


class Numbers:
    """The numbers the laws read: a knob's entries of the step's knob input, else the config's value.

    Structural decisions (is the term there?) are taken on the configuration itself, never here."""

    def __init__(self, cfg: ControllerConfig, names=(), sym=None):
        self._cfg, self._values = cfg, {}
        i = 0
        for k in graph_knobs(names):
            size = KNOBS[k].size
            part = sym[i:i + size]
            self._values[k] = part[0] if size == 1 else tuple(part[j] for j in range(size))
            i += size

    def __getattr__(self, name: str):
        values = self.__dict__.get("_values", {})
        if name in values:
            return values[name]
        return getattr(self.__dict__["_cfg"], name)


def with_values(cfg: ControllerConfig, changes: dict) -> ControllerConfig:
    """cfg with absolute knob values changed (vectors as tuples), validated like any configuration."""
    clean = {k: tuple(float(x) for x in v) if KNOBS[k].size > 1 else float(v) for k, v in changes.items()}
    return cfg.replace(**clean) if not cfg.is_relative else dataclasses.replace(cfg, **clean)
