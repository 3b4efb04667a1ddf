"""The limits of a sweep spec, checked when it is loaded, before anything is written.

The same sample-count and memory checks as `simulate` (wmr_codegen.sim.limits),
a bound on the number of runs, and the checks that need the model: every
parameter that the factor ranges can reach stays positive (but `a`) and inside
the magnitudes of params.py, M of (5) stays well conditioned at every corner of
the factor box (and M + dM, with the payload a run can draw, at every corner of the
box and at every design point), and the target is not faster than each controller's wheel-speed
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
    bounds = {"noise_density": (0, ss.MAX_SIGMA, None), "bias": (-ss.MAX_SIGMA, ss.MAX_SIGMA, None),
              "bias_walk": (0, ss.MAX_SIGMA, None), "rate": (0, ss.MAX_RATE, f"above 0 and at most {ss.MAX_RATE:g} Hz"),
              "position_sigma": (0, ss.MAX_SIGMA, None), "heading_sigma": (0, math.pi, None), "dropout": (0, 1, "from 0 to below 1")}
    for (group, key), d in dists.items():
        name = f"vary.sensors.{group}.{key}"
        if (group, key) in ss.COMPILED:
            raise InputError(file, name, "is compiled into the loop (the fix delay line's length): give it in the sensors file, "
                             "and sweep it with one spec per value")
        if key == "counts_per_rev":  # the sensors TOML's rule, at each end (a draw is rounded to a whole count)
            for x in (d.a, d.b) if d.kind == "uniform" else (d.a,):
                ss.counts_per_rev(x, file, name)
            continue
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
    from wmr_codegen.sim.scenario import check_reachable, load_scenario, time_scenario
    from wmr_codegen.sim.sweep.dists import timing_tau_max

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
    from wmr_codegen.estimator.settings import check_wheel_bandwidth
    from wmr_codegen.sensors.suite import load_suite

    raw = not load_suite(spec.sensors).ideal  # the firmware's EKF and wheel observer run at the spec's rate
    for c in spec.controllers:
        cfg = load_config(c.config)
        if raw:
            check_wheel_bandwidth(cfg.wheel_bandwidth, spec.rate, str(c.config), f"the rate of {f}")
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
    from wmr_codegen.controller.robot import for_robot
    from wmr_codegen.unmodeled import run_top_speed_source, top_speed_source

    top = spec.factors.get("motor_top_speed")
    robot = {**model.unmodeled, **({"motor_top_speed": top.a} if top is not None else {})}
    top_from = (top_speed_source(robot, f, "vary.unmodeled.motor_top_speed") if top is not None
                else run_top_speed_source(None, "", model))
    for name in spec.scenarios or (spec.scenario,):
        sc = scenario if name == spec.scenario else load_scenario(name)
        if spec.duration is not None:
            sc = sc.replace(duration=spec.duration, steady_state_from=min(sc.steady_state_from, spec.duration / 2))
        sc = sc.replace(tau_max=timing_tau_max(spec.to_json(), sc.tau_max))
        for cfg in configs:
            rc = for_robot(cfg, model, unmodeled=robot, speed_from=top_from)
            check_reachable(time_scenario(sc, model, rc), model.params, rc, spec.rate, top_from)


def check_factor_box(spec, model) -> None:
    """Every parameter the factors reach: positive (a: any sign), inside params' magnitudes,
    and M of (5) well conditioned at each corner of the box of factor ranges; with a payload
    (vary.unmodeled or the model's), M + dM too, at each corner of the joint box
    (payload_corner_problem). check_design_rows then checks every point the sweep draws."""
    from wmr_codegen.params import MAX_MAGNITUDE, MIN_MAGNITUDE, PARAMETER_KEYS, check_inertia
    from wmr_codegen.sim.plant import parametric_inertia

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
    payload = payload_ranges(spec, model)
    if not ranges and not any(v for r in payload.values() for v in r):
        return
    inertia, share = parametric_inertia(model)
    for corner in itertools.product(*ranges.values()):
        params = {**model.params, **dict(zip(ranges, corner))}
        try:
            check_inertia(params, spec.source, inertia)
        except InputError as exc:
            blamed = exc.key if exc.key in ranges else next(k for k in PARAMETER_KEYS if k in ranges)
            problem = exc.reason.split("M of (5) ", 1)[-1]
            raise InputError(spec.source, f"vary.params.{blamed}",
                             f"at a corner of the factor ranges ({blamed} = {params[blamed]:g}) M of (5) {problem}") from None
        found = payload_corner_problem(params, payload, inertia, share)
        if found is not None:
            key, problem = found
            if key in spec.factors:
                name = f"vary.unmodeled.{key}"
            else:  # the model's own payload, made unusable by the factors
                name = f"vary.params.{next(iter(ranges))}" if ranges else "model"
            where = ", ".join(f"{k} = {v:g}" for k, v in zip(ranges, corner))
            raise InputError(spec.source, name, (f"with the parameters at ({where}) " if where else "") + problem)


def payload_ranges(spec, model) -> dict[str, tuple[float, float]]:
    """[lo, hi] of each payload key a run can draw: vary.unmodeled's (a Gaussian to its mean +- 7.1
    std, as spec._dist bounds it), else the model's value (0 without one)."""
    from wmr_codegen.params import PAYLOAD_KEYS

    out = {}
    for k in PAYLOAD_KEYS:
        d = spec.factors.get(k)
        if d is None:
            x = float(model.unmodeled.get(k, 0.0))
            out[k] = (x, x)
        elif d.kind == "uniform":
            out[k] = (d.a, d.b)
        elif d.kind == "normal":
            out[k] = (d.a - 7.1 * d.b, d.a + 7.1 * d.b)
        else:
            out[k] = (d.a, d.a)
    return out


def payload_corner_problem(params: dict, payload: dict[str, tuple[float, float]], inertia, share) -> tuple[str, str] | None:
    """(payload key, what is wrong) if M + dM is unusable at a corner of the box `payload`, else None
    (params.loaded_inertia_problem at each corner). Between the corners check_design_rows checks
    every run the sweep draws."""
    from wmr_codegen.params import loaded_inertia_problem

    if not any(v for r in payload.values() for v in r):
        return None
    for corner in sorted(set(itertools.product(*payload.values()))):
        values = dict(zip(payload, corner))
        found = loaded_inertia_problem(params, values, inertia, share)
        if found is not None:
            key, problem = found
            where = ", ".join(f"{k} = {v:g}" for k, v in values.items() if v)
            return key, f"at a corner of the payload's ranges ({where}) {problem}"
    return None


def check_design_rows(spec, model, rows: dict[str, np.ndarray]) -> None:
    """M + dM of every design point (the factors on the model's parameters and the payload it
    draws, as run_inputs gives them to the plant) is usable in double, as the corners are
    (check_factor_box): a row never integrates a meaningless M. rows: sweep.spec.design(spec).
    The first bad point is named with its values and the key to blame."""
    from wmr_codegen.params import PAYLOAD_KEYS, check_inertia, loaded_inertia_problem
    from wmr_codegen.sim.plant import parametric_functions, parametric_inertia

    varied = [k for k in model.params if f"{k}_factor" in rows]
    drawn = [k for k in PAYLOAD_KEYS if k in rows]
    if not any(spec.factors[f].swept for f in [f"{k}_factor" for k in varied] + drawn):
        return  # one robot: check_factor_box's only corner
    fns, keys = parametric_functions(model)
    n = len(rows["seed"])
    par = np.array([model.params[k] * (rows[f"{k}_factor"] if f"{k}_factor" in rows else 1.0) * np.ones(n) for k in keys])
    pay = np.array([rows[k] if k in rows else np.full(n, float(model.unmodeled.get(k, 0.0))) for k in PAYLOAD_KEYS])
    M = np.array(fns["M"].map(n)(par))
    if "payload_M" in fns:
        M = M + np.array(fns["payload_M"].map(n)(par, pay))
    mats = M.reshape(2, n, 2).transpose(1, 0, 2)  # CasADi's map puts the n results side by side
    inertia, share = parametric_inertia(model)
    for bad in np.flatnonzero(~_usable(mats)):  # each named by the scalar checks (the same test, unvectorised)
        params = {k: float(par[j, bad]) for j, k in enumerate(keys)}
        values = {k: float(pay[j, bad]) for j, k in enumerate(PAYLOAD_KEYS)}
        where = ", ".join([f"{k} = {params[k]:g}" for k in varied] + [f"{k} = {values[k]:g}" for k in PAYLOAD_KEYS if values[k]])
        try:
            check_inertia(params, spec.source, inertia)
        except InputError as exc:
            name = f"vary.params.{exc.key if exc.key in varied else varied[0]}" if varied else "model"
            raise InputError(spec.source, name, f"design point {bad} ({where}): "
                             + exc.reason.split(": ", 1)[-1]) from None
        found = loaded_inertia_problem(params, values, inertia, share)
        if found is not None:
            key, problem = found
            name = f"vary.unmodeled.{key}" if key in spec.factors else f"vary.params.{varied[0]}" if varied else "model"
            raise InputError(spec.source, name, f"design point {bad} ({where}): {problem}")


def _usable(mats: np.ndarray) -> np.ndarray:
    """params.inertia_problem(m) is None for each 2x2 matrix m of mats (n x 2 x 2), vectorised."""
    from wmr_codegen.params import MAX_CONDITION

    with np.errstate(all="ignore"):
        finite = np.all(np.isfinite(mats), axis=(1, 2))
        eig = np.linalg.eigvalsh(np.where(finite[:, None, None], (mats + mats.transpose(0, 2, 1)) / 2, np.eye(2)))
        lo, hi = eig[:, 0], eig[:, -1]
        return finite & np.all(np.isfinite(eig), axis=1) & (lo > 0) & (hi / lo <= MAX_CONDITION)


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
