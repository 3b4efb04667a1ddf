"""Every input of `tune` checked before its output directory is touched.

A refused option leaves nothing on disk, so the corrected command starts afresh rather than
meeting "holds a search already". The numbers of the request are checked here, each error naming
`command line` and the option; the user's files (robot, start, compare, scenarios, sensors,
bounds) are loaded; and the sweep specs `tune` will write (the search's set, its nominal runs, the
certificate) are written to a temporary directory and loaded as `sweep` loads them, so that what the
sweep loader would refuse is refused now, blamed on the option that put it there rather than on
the generated file.
"""
from __future__ import annotations

import math
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

from wmr_codegen.errors import InputError
from wmr_codegen.sim.limits import MAX_SEED, seed_option
from wmr_codegen.sim.scenario import MAX_MAGNITUDE

CL = "command line"


@dataclass(frozen=True)
class Inputs:
    """What the checks resolved: the scenarios as the written specs must name them (a user's file
    by its absolute path: the specs live in DIR/search, not where the command ran), the torque
    limit, and the certificate's seed."""

    scenarios: tuple[str, ...]
    tau_max: float
    certificate_seed: int


def _positive_finite(value, option: str) -> None:
    if value is not None and not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise InputError(CL, option, f"must be a positive finite number (got {value!r})")


def _range(r, option: str, *, positive: bool) -> None:
    lo, hi = (float(v) for v in r)
    ok = all(math.isfinite(v) and (v > 0 if positive else v >= 0) and v <= MAX_MAGNITUDE for v in (lo, hi))
    if not ok or lo > hi:
        low = "0 < LO" if positive else "0 <= LO"
        raise InputError(CL, option, f"must be LO:HI with {low} <= HI <= {MAX_MAGNITUDE:g}, or one number (got {lo:g}:{hi:g})")


def check_numbers(req) -> int:
    """The request's own numbers (tune.run.Request); returns the certificate's seed."""
    for name, option in (("points", "--points"), ("trials", "--trials")):
        v = getattr(req, name)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise InputError(CL, option, f"must be a whole number of at least 1 (got {v!r})")
    if req.certificate_runs < 500:
        raise InputError(CL, "--certificate-runs", f"a certificate has at least 500 runs (got {req.certificate_runs})")
    _positive_finite(req.rate, "--rate")
    _positive_finite(req.tau_max, "--tau-max")
    _positive_finite(req.duration, "--duration")  # 0 is no horizon, not "the scenario's own"
    if req.timeout_min is not None and not req.timeout_min > 0:  # inf: no time limit
        raise InputError(CL, "--timeout", f"must be positive (got {req.timeout_min})")
    if not 0 < req.target < 1:
        raise InputError(CL, "--target", f"must be between 0 and 1 (got {req.target})")
    if req.max_clipped is not None and not 0 <= req.max_clipped <= 1:
        raise InputError(CL, "--max-clipped", f"must be from 0 to 1 (got {req.max_clipped})")
    _range(req.mass, "--mass", positive=True)
    _range(req.inertia, "--inertia", positive=True)
    _range(req.slip, "--slip", positive=False)
    seed = seed_option(req.seed, CL, "--seed")
    if req.certificate_seed is not None:
        cseed = seed_option(req.certificate_seed, CL, "--certificate-seed")
    elif seed == MAX_SEED:
        raise InputError(CL, "--seed", "the certificate's seed is --seed + 1, beyond 2**64 - 1: give --certificate-seed")
    else:
        cseed = seed + 1
    if cseed == seed:
        raise InputError(CL, "--certificate-seed", "must differ from --seed (the search's design)")
    if req.knobs is not None:
        if not req.knobs or any(not k for k in req.knobs):
            raise InputError(CL, "--knobs", f"must name one or more knobs, A,B,... (got {','.join(req.knobs)!r})")
        if len(set(req.knobs)) != len(req.knobs):
            twice = sorted({k for k in req.knobs if req.knobs.count(k) > 1})
            raise InputError(CL, "--knobs", f"names {', '.join(twice)} more than once")
    return cseed


def _scenario(name: str) -> str:
    """A packaged name as it is; a file by its absolute path (loaded here, so a bad one is refused now)."""
    from wmr_codegen.sim.scenario import load_scenario, packaged

    if name in packaged():
        return name
    p = Path(name)
    if not p.exists():
        raise InputError(CL, "--scenario", f"no such file or packaged name: {name!r} (packaged: {', '.join(packaged())})")
    load_scenario(p)
    return str(p.resolve())


def _robot(req) -> tuple[str, float | None]:
    """The model directory the checks' specs name (a table's model is generated only later, into
    DIR/model: the packaged one stands in, its parameter keys are the same) and the rated torque."""
    from wmr_codegen.model import Model

    if req.robot is None:
        m = Model.load()
        return str(m.source), m.ratings.plant_torque_limit
    p = Path(req.robot)
    if p.is_dir():
        if not (p / "model_functions.py").is_file():
            raise InputError(str(p), None, "is not a directory written by 'wmr-codegen generate'")
        m = Model.load(p.resolve())
        return str(p.resolve()), m.ratings.plant_torque_limit
    from wmr_codegen.params import load_params, load_ratings, load_unmodeled

    load_params(p), load_unmodeled(p)
    rated = load_ratings(p).get("torque_limit")
    return str(Model.load().source), rated


# The keys of a written spec, and the option that sets each (tune.problem.spec_text).
_OPTION = {"duration": "--duration", "rate": "--rate", "scenario": "--scenario", "sensors": "--sensors", "knobs": "--knobs",
           "model": "--robot", "vary.tau_max": "--tau-max", "vary.slip_scale": "--slip", "vary.params.m_c": "--mass",
           "vary.params.m_w": "--mass", "vary.params.I_c": "--inertia", "vary.params.I_w": "--inertia"}


def _blame(exc: InputError, spec: Path, certificate: bool, req) -> InputError:
    """The error of a written spec, named by the option (or the user's file and key) it came from."""
    if exc.file != str(spec):  # a file the spec names (a scenario, a configuration): its own error, the spec's name out
        return InputError(exc.file, exc.key and exc.key.replace(str(spec), CL), exc.reason.replace(str(spec), CL))
    key = exc.key or ""
    if key == "seed":
        return InputError(CL, "--certificate-seed" if certificate else "--seed", exc.reason)
    if key == "runs":
        return InputError(CL, "--certificate-runs" if certificate else "--points", exc.reason)
    m = re.fullmatch(r"controller\[(\d+)\]\.config", key)
    if m:
        i = int(m.group(1))
        return InputError(CL, "--compare" if certificate and i > 0 else "--start", exc.reason)
    if key.startswith("success."):
        bound = key[len("success."):]
        if bound == "max_clipped_fraction" and req.max_clipped is not None:
            return InputError(CL, "--max-clipped", exc.reason)
        from wmr_codegen.tune.bounds import ROWS

        return InputError(CL, "--bounds", exc.reason) if req.bounds in ROWS else InputError(req.bounds, bound, exc.reason)
    if key in _OPTION:
        return InputError(CL, _OPTION[key], exc.reason)
    return InputError(CL, None, f"the options make a sweep spec refused at its key {key!r}: {exc.reason}")


def check_request(req, bounds: dict, bounds_name: str, sensors: str) -> Inputs:
    """Everything `tune` will read, read now; the specs it will write, loaded now (in a temporary
    directory). Raises InputError naming the option, or the user's file and key."""
    from wmr_codegen.controller.config import default_config_path, load_config
    from wmr_codegen.sim.sweep.judge import load_model
    from wmr_codegen.sim.sweep.spec import load_spec
    from wmr_codegen.tune.problem import Problem, spec_text

    cseed = check_numbers(req)
    if not req.scenarios:
        raise InputError(CL, "--scenario", "give one or more scenarios")
    scenarios = tuple(_scenario(s) for s in req.scenarios)
    model_dir, rated = _robot(req)
    tau_max = req.tau_max if req.tau_max is not None else rated
    if not tau_max:
        raise InputError(CL, "--tau-max", "the robot has no rated torque_limit: give the limit to tune under")
    start = str(Path(req.start).resolve()) if req.start is not None else str(default_config_path())
    compare = []
    for c in req.compare:
        load_config(c)  # the user's file, its own error
        compare.append(str(Path(c).resolve()))
    from wmr_codegen.sensors.suite import load_suite

    try:  # the fix delay in samples at this rate (the suite's latency x --rate) has a limit of its own
        load_suite(sensors).latency_samples(req.rate)
    except InputError as exc:
        raise InputError(CL, "--rate", exc.reason) from None
    problem = Problem(model_dir, scenarios, sensors, req.rate, float(tau_max), bounds, bounds_name, tuple(req.mass),
                      tuple(req.inertia), tuple(req.slip), req.duration)
    knobs = tuple(req.knobs) if req.knobs is not None else ()
    points = math.ceil(req.certificate_runs / len(scenarios))
    specs = (
        ("search", False, dict(seed=req.seed, points=req.points, controllers=[("trial", start)], knobs=knobs)),
        ("nominal", False, dict(seed=req.seed, points=1, controllers=[("trial", start)], knobs=knobs, nominal=True)),
        ("certificate", True, dict(seed=cseed, points=points,
                                   controllers=[("tuned", start)] + [(f"compare {i + 1}", c) for i, c in enumerate(compare)])),
    )
    param_keys = tuple(load_model(model_dir).params)
    with tempfile.TemporaryDirectory(prefix="wmr-tune-check-") as tmp:
        for name, certificate, kw in specs:
            path = Path(tmp) / f"{name}.toml"
            path.write_text(spec_text(problem, title=f"the {name} spec of tune, checked", **kw))
            try:
                load_spec(path, param_keys=param_keys)
            except InputError as exc:
                raise _blame(exc, path, certificate, req) from None
    return Inputs(scenarios, float(tau_max), cseed)
