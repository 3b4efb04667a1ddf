"""The limits of a sweep spec, checked when it is loaded, before anything is written (issue 16).

The same sample-count and memory checks as `simulate` (wmr_codegen.sim.limits),
a bound on the number of runs, and the checks that need the model: every
parameter that the factor ranges can reach stays positive (but `a`) and inside
the magnitudes of params.py, M of (5) stays well conditioned at every corner of
the factor box, and the target is not faster than each controller's wheel-speed
bound allows. Each error names the spec file and the key. The limits and their
reasons are in docs/DECISIONS.md, section 8.
"""
from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np

from wmr_codegen.errors import InputError
from wmr_codegen.sim import limits

# 10^6 closed loops: at 40 s and 1 kHz, about 14 hours on one core with the compiled loop.
MAX_RUNS = 1_000_000
# The results table: about 450 bytes a run in pandas (measured, 53 columns), held about twice
# while the chunks are concatenated, plus the design and the chunk records: 2 KiB a run.
RESULT_BYTES_PER_RUN = 2048
DEFAULT_RATE = 1000.0


def check_runs(runs: object, file: str, key: str) -> int:
    """A run count: a whole number 1 ... MAX_RUNS whose results table fits in memory."""
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise InputError(file, key, f"must be a whole number of at least 1 (got {runs!r})")
    if runs > MAX_RUNS:
        raise InputError(file, key, f"{runs} runs are more than the limit of {MAX_RUNS:.0e}")
    need, budget = runs * RESULT_BYTES_PER_RUN, limits.memory_budget()
    if need > budget:
        raise InputError(file, key, f"the results of {runs} runs need about {need / 2**30:.3g} GiB, more than the "
                                    f"{budget / 2**30:.3g} GiB a sweep may use")
    return runs


def check_sensor_factors(file: str, dists: dict, suite) -> None:
    """[vary.sensors] of a raw suite: each value inside the bounds a sensors TOML has (sensors.suite),
    and nothing that the loop compiles in. dists: (table, key) -> spec.Dist; suite: the spec's SensorSuite."""
    from wmr_codegen.sensors import suite as ss

    # key -> (lo, hi, what): the checks of sensors.suite.load_suite; a fix rate must be above 0, a dropout below 1.
    bounds = {"counts_per_rev": (1, ss.MAX_CPR, f"from 1 to {ss.MAX_CPR} counts (rounded to a whole count per run)"),
              "noise_density": (0, ss.MAX_SIGMA, None), "bias": (-ss.MAX_SIGMA, ss.MAX_SIGMA, None),
              "bias_walk": (0, ss.MAX_SIGMA, None), "rate": (0, ss.MAX_RATE, f"above 0 and at most {ss.MAX_RATE:g} Hz"),
              "position_sigma": (0, ss.MAX_SIGMA, None), "heading_sigma": (0, math.pi, None), "dropout": (0, 1, "from 0 to below 1")}
    for (group, key), d in dists.items():
        name = f"vary.sensors.{group}.{key}"
        if (group, key) in ss.COMPILED:
            raise InputError(file, name, "is compiled into the loop (the fix delay line's length): give it in the sensors file, "
                             "and sweep it with one spec per value")
        lo, hi, what = bounds[key]
        # what a run can draw: a Gaussian (bias only; the others are non-negative) reaches 7.1 std (spec._GAUSS_REACH)
        values = (d.a, d.b) if d.kind == "uniform" else (d.a - 7.1 * d.b, d.a + 7.1 * d.b) if d.kind == "normal" else (d.a,)
        for x in values:
            if not lo <= x <= hi or (key == "rate" and x == 0) or (key == "dropout" and x == 1):
                raise InputError(file, name, f"must be {what or f'from {lo:g} to {hi:g}'} (got {x:g})")
        if key == "heading_sigma":
            if suite.fix_heading_sigma == 0:
                raise InputError(file, name, f"the suite {suite.name!r} has no heading fixes (heading_sigma = 0), which is "
                                 "compiled into the loop; remove it, or use a suite with heading fixes")
            if min(values) <= 0:
                raise InputError(file, name, f"must stay above 0 (got {min(values):g}): whether the fixes carry a heading "
                                 "is compiled into the loop")


def check_spec(spec, duration_given: bool, param_keys: tuple[str, ...] | None) -> None:
    """Sample count, memory per run and, with the model's parameter keys known, the
    factor box and the target's speed. spec: a sweep.spec.Spec."""
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.core import N_DIAG, memory_size
    from wmr_codegen.sim.scenario import check_reachable, load_scenario

    f = spec.source
    scenario = load_scenario(spec.scenario)
    own = scenario.duration
    if spec.duration is not None:
        scenario = scenario.replace(duration=spec.duration, steady_state_from=min(scenario.steady_state_from, spec.duration / 2))
    duration_from = limits.Source(f, "duration") if duration_given else limits.Source(scenario.source, "duration")
    rate_from = limits.Source(f, "rate")
    nominal = (own, DEFAULT_RATE)
    samples = limits.check_sample_count(scenario.duration, spec.rate, "sampled", duration_from, rate_from, nominal)
    configs = []
    for c in spec.controllers:
        cfg = load_config(c.config)
        configs.append(cfg.replace(law=c.law) if c.law else cfg)
    # One run in flight holds its noise input and nothing else of the horizon's length, far less
    # than the time series `simulate` keeps; that estimate (without mapaccum's work) bounds it.
    budget = limits.memory_budget()
    for cfg in configs:
        per = limits.bytes_per_sample(cfg.n_sigma, memory_size(cfg), N_DIAG)
        if samples * per > budget:
            src = limits.culprit(scenario.duration, spec.rate, duration_from, rate_from, nominal,
                                 lambda n, per=per: n * per <= budget)
            limits.check_memory(samples, cfg.n_sigma, memory_size(cfg), N_DIAG, src, budget=budget)
    if param_keys is None:
        return
    from wmr_codegen.model import Model

    model = Model.load(spec.model)
    check_factor_box(spec, model)
    from wmr_codegen.unmodeled import robot_config

    top = spec.factors.get("motor_top_speed")
    robot = {**model.unmodeled, **({"motor_top_speed": top.a} if top is not None else {})}
    for name in spec.scenarios or (spec.scenario,):
        sc = scenario if name == spec.scenario else load_scenario(name)
        if spec.duration is not None:
            sc = sc.replace(duration=spec.duration, steady_state_from=min(sc.steady_state_from, spec.duration / 2))
        for cfg in configs:
            check_reachable(sc, model.params, robot_config(cfg, robot), spec.rate)


def check_factor_box(spec, model) -> None:
    """Every parameter the factors reach: positive (a: any sign), inside params' magnitudes,
    and M of (5) well conditioned at each corner of the box of factor ranges."""
    from wmr_codegen.params import MAX_MAGNITUDE, MIN_MAGNITUDE, PARAMETER_KEYS, check_inertia
    from wmr_codegen.sim.plant import parametric_functions

    ranges = {}
    for k, nominal in model.params.items():
        d = spec.factors.get(f"{k}_factor")
        if d is None:
            continue
        key = f"vary.params.{k}"
        lo, hi = (d.a, d.a) if d.kind == "fixed" else (d.a, d.b)
        if k != "a" and not lo > 0:
            raise InputError(spec.source, key, f"a factor of {lo:g} makes {k} = {lo * nominal:g}; {k} must stay positive")
        for x in (lo * nominal, hi * nominal):
            if abs(x) > MAX_MAGNITUDE or (x != 0 and abs(x) < MIN_MAGNITUDE):
                raise InputError(spec.source, key, f"makes {k} = {x:g}, outside {MIN_MAGNITUDE:g} ... {MAX_MAGNITUDE:g} in magnitude")
        ranges[k] = (lo * nominal, hi * nominal)
    if not ranges:
        return
    fns, keys = parametric_functions(model)
    inertia = lambda p: np.array(fns["M"](np.array([p[k] for k in keys], dtype=float)))  # noqa: E731
    for corner in itertools.product(*ranges.values()):
        params = {**model.params, **dict(zip(ranges, corner))}
        try:
            check_inertia(params, spec.source, inertia)
        except InputError as exc:
            blamed = exc.key if exc.key in ranges else next(k for k in PARAMETER_KEYS if k in ranges)
            problem = exc.reason.split("M of (5) ", 1)[-1]
            raise InputError(spec.source, f"vary.params.{blamed}",
                             f"at a corner of the factor ranges ({blamed} = {params[blamed]:g}) M of (5) {problem}") from None


def check_saved_chunks(chunks: Path, saved: list) -> None:
    """Every chunk a resumed sweep keeps must read back: it was written whole and renamed, so one that
    does not was damaged or put there by something else, and is named rather than trusted."""
    import pyarrow.parquet as pq

    for task in saved:
        path = chunks / task.name
        try:
            meta = pq.read_metadata(path)
            rows = meta.num_rows
            if rows != task.size:
                raise ValueError(f"{rows} rows instead of {task.size}")
            names = meta.schema.names
        except (OSError, ValueError) as exc:
            raise InputError(str(path), None, f"is not a chunk this sweep wrote ({str(exc)[:120]}); delete it and pass "
                             "--resume to compute it again") from None
        if "finished" not in names:  # a row's status then meant "finished", not "tracks" (sim.verdict)
            raise InputError(str(path), None, "was written by an older wmr-codegen, whose status said ok for a run that did "
                             "not track; run the sweep again into another --out")
