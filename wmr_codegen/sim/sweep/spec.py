"""SPEC.toml of a sweep: scenario, controllers, run count, what varies and how, success criterion.

    scenario = "example1"          # packaged name or a scenario TOML (relative to this file), or a list
                                   # of them: every design point then runs in each (the same robots)
    runs = 1000                    # closed loops in total, shared equally between the controllers
    seed = 2024                    # of the Sobol design and of the sensor noise
    model = "build/my_robot"       # optional: a directory `generate` wrote (default: packaged Table 1)
    duration = 40.0                # optional: overrides the scenario's
    rate = 1000.0                  # controller rate, Hz
    chunk = 50                     # runs per chunk (a chunk file, a Dask task)
    tracking_bound = [0.025, 0.013]  # optional: m, within it a row's status is ok (sim.verdict); default the
                                   # [success] max_abs_e (a number, or [e_1, e_2] for each component)
    knobs = ["Lambda", "damping"]  # optional: controller numbers that are run-time inputs of the loop
                                   # (wmr_codegen.controller.knobs): controllers that differ only in them
                                   # share one compiled loop (what `tune` uses)

    [[controller]]                 # one or more
    name = "proposed"              # a label for the report
    config = "controller_smooth.toml"  # packaged name or a controller TOML (default: the default)
    law = "proposed"               # optional: overrides the config's law

    [vary]                         # a number is fixed; [lo, hi] is uniform; {normal = [mean, std]} is Gaussian
    slip_scale = [0.0, 2.0]        # factor on every slip signal of (31)
    tau_max = 30.0                 # N m per wheel, 0 = no limit
    [vary.params]                  # factors on the model's parameter table
    m_c = [0.7, 1.3]
    [vary.initial_pose]            # absolute: x (m), y (m), theta (rad); default the scenario's
    [vary.tau_dist]                # R, L (N m)
    [vary.noise]                   # standard deviations: position (m), heading (rad), wheel_speed (rad/s)
    [vary.unmodeled]               # absolute values of the plant's unmodeled dynamics (wmr_codegen.unmodeled:
                                   # friction, payload, motor); motor_top_speed one value (v_max derives from it)
    [vary.sensors.encoders]        # a raw suite's run-time numbers (`sensors`), as in its TOML: counts_per_rev
    [vary.sensors.gyro]            # (whole numbers; a draw is rounded to a whole count); noise_density, bias, bias_walk;
    [vary.sensors.fixes]           # position_sigma, heading_sigma (> 0 only, with heading fixes), rate, dropout.
                                   # Columns sensors_<table>_<key>; fixes.latency is compiled in, not varied

    [success]                      # a run succeeds when it reached its end (every sample finite) and ...
    max_abs_e = 0.05               # m: steady-state max|e| of both components at most this ([e_1, e_2]: each its own)
    max_abs_tau = 30.0             # N m: steady-state peak |tau| (applied) at most this
    max_saturated_fraction = 0.5   # optional: steady-state share of clipped samples at most this (0 allowed)
    max_clipped_fraction = 0.01    # optional: share of all the run's samples clipped (the transient too) at most this
    max_tau_variation = 0.05       # optional: N m per sample, steady-state mean |tau_k - tau_k-1| at most this
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wmr_codegen.controller.config import data_path
from wmr_codegen.errors import InputError
from wmr_codegen.sim.sweep.dists import Dist, _dist  # noqa: F401 (Dist is part of this module's API)
from wmr_codegen.sim.limits import seed_option
from wmr_codegen.sim.scenario import MAX_MAGNITUDE
from wmr_codegen.sim.sweep.checks import check_runs, check_spec
from wmr_codegen.tomlio import check_keys, number, read_toml, table

PACKAGED = ("robustness", "postures", "unmodeled")
# How far a Gaussian factor reaches: the design's coordinates are clipped to [1e-12, 1 - 1e-12].
# Every input a run takes, in the order of the design's dimensions (the swept ones only).
POSE_KEYS, DIST_KEYS, NOISE_KEYS = ("x", "y", "theta"), ("R", "L"), ("position", "heading", "wheel_speed")
SENSOR_COUNTS = "sensors_encoders_counts_per_rev"


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    config: str  # absolute path of the controller TOML
    law: str | None = None


@dataclass(frozen=True)
class Spec:
    name: str
    source: str
    scenario: str  # packaged name or absolute path
    runs: int
    seed: int
    controllers: tuple[ControllerSpec, ...]
    factors: dict[str, Dist]  # column name -> distribution, for every input (fixed or swept)
    success: dict[str, float]
    model: str | None = None
    duration: float | None = None
    rate: float = 1000.0
    chunk: int = 50
    extra: dict = field(default_factory=dict, compare=False)
    sensors: str | None = None  # packaged suite name or absolute path; None is ideal
    scenarios: tuple[str, ...] = ()  # when the spec names several: every point runs in each
    tracking_bound: tuple[float, float] | None = None  # m; None: the [success] max_abs_e
    knobs: tuple[str, ...] = ()  # controller numbers given to the compiled loop at run time

    @property
    def points(self) -> int:
        """Design points: every point runs with every controller (a paired comparison), in every scenario."""
        return math.ceil(self.runs / (len(self.controllers) * max(1, len(self.scenarios))))

    def swept(self) -> list[str]:
        return [k for k, d in self.factors.items() if d.swept]

    def to_json(self) -> dict:
        return {
            "name": self.name, "scenario": self.scenario, "runs": self.runs, "seed": self.seed,
            "controllers": [c.__dict__ for c in self.controllers], "factors": {k: d.to_json() for k, d in self.factors.items()},
            "success": self.success, "model": self.model, "duration": self.duration, "rate": self.rate, "chunk": self.chunk,
            # Only when given, so that the digest of a spec without sensors (and its --resume) stays as it was.
            **({"sensors": self.sensors} if self.sensors is not None else {}),
            **({"scenarios": list(self.scenarios)} if len(self.scenarios) > 1 else {}),
            **({"tracking_bound": list(self.tracking_bound)} if self.tracking_bound is not None else {}),
            **({"knobs": list(self.knobs)} if self.knobs else {}),
        }

    def status_bound(self) -> tuple[float, float]:
        """The tracking bound a row's status is judged against (sim.scenario.status_bound_of)."""
        from wmr_codegen.sim.scenario import status_bound_of

        return status_bound_of(self.tracking_bound, self.success)

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_json(), sort_keys=True).encode()).hexdigest()

    def with_runs(self, runs: int) -> "Spec":
        """The spec with another run count (`--runs`), checked as the spec's own."""
        import dataclasses

        from wmr_codegen.sim.sweep.checks import check_runs

        return dataclasses.replace(self, runs=check_runs(runs, "command line", "--runs"))


def _resolve(text: str, base: Path, packaged_dir: str, names: tuple[str, ...] | None, file: str, key: str) -> str:
    """A packaged name (kept as is for scenarios, made a path otherwise) or a path relative to the spec, of a
    regular file: "", a directory or a device (or a link to one) is refused naming the spec and the key."""
    if names is not None and text in names:
        return text
    if text == "":
        raise InputError(file, key, "is empty: give a packaged name or a TOML file (relative to this spec)")
    packaged = data_path(f"{packaged_dir}{text}") if packaged_dir is not None else None
    p = Path(text)
    for cand in ([base / p] if not p.is_absolute() else [p]) + ([packaged] if packaged else []):
        try:
            if cand.exists():
                real = cand.resolve()
                if not real.is_file():
                    what = "a directory" if real.is_dir() else "not a regular file (a device, FIFO or socket)"
                    via = f" (a link to {real})" if real != cand.parent.resolve() / cand.name else ""
                    raise InputError(file, key, f"{text!r}{via} is {what}; give a TOML file")
                return str(real)
        except (OSError, ValueError) as exc:  # a name too long, a NUL byte, a loop of links
            raise InputError(file, key, f"not a usable path ({exc})"[:200]) from None
    raise InputError(file, key, f"no such file or packaged name: {text!r}")


def _sensors(t: dict, base: Path, f: str, vary: dict) -> str | None:
    """The spec's `sensors` (a packaged suite or a file relative to the spec), loaded once to check it."""
    from wmr_codegen.sensors.suite import BUILTIN, load_suite

    if "sensors" not in t:
        return None
    text = t["sensors"]
    if not isinstance(text, str):
        raise InputError(f, "sensors", f"must be a packaged suite ({', '.join(BUILTIN)}) or a sensors TOML (got {text!r})")
    name = text if text in BUILTIN else _resolve(text, base, None, None, f, "sensors")
    if not load_suite(name).ideal and vary.get("noise"):
        raise InputError(f, "vary.noise", "white noise applies to the ideal sensors only; the spec's sensors model their own")
    return name


def _vary_sensors(vary: dict, f: str, sensors: str | None) -> dict[str, Dist]:
    """vary.sensors: the raw suite's run-time numbers (sensors.suite.RUNTIME), checked by checks.check_sensor_factors."""
    from wmr_codegen.sensors.suite import COMPILED, RUNTIME, load_suite
    from wmr_codegen.sim.sweep.checks import check_sensor_factors

    if "sensors" not in vary:
        return {}
    groups = {g: [k for gg, k in (*RUNTIME, *COMPILED) if gg == g] for g, _ in RUNTIME}
    sensors_table = table(vary["sensors"], f, "vary.sensors", groups)
    check_keys(sensors_table, groups, f, prefix="vary.sensors.")
    suite = load_suite(sensors)
    if suite.ideal:
        raise InputError(f, "vary.sensors", f"needs a raw sensor suite (spec key `sensors`, got {suite.name!r}); "
                         "the ideal suite's white noise is [vary.noise]")
    dists = {}
    for g, keys in groups.items():
        group = table(sensors_table.get(g, {}), f, f"vary.sensors.{g}", keys)
        check_keys(group, keys, f, prefix=f"vary.sensors.{g}.")
        for k in keys:
            if k in group:
                name = f"vary.sensors.{g}.{k}"
                dists[(g, k)] = _counts(group[k], f, name) if k == "counts_per_rev" else _dist(group[k], f, name, nonnegative=k != "bias")
    check_sensor_factors(f, dists, suite)
    return {f"sensors_{g}_{k}": d for (g, k), d in dists.items()}


def _counts(value: Any, file: str, key: str) -> Dist:
    """vary.sensors.encoders.counts_per_rev: a whole number or a range [lo, hi] of them, by the sensors
    TOML's own rule (sensors.suite.counts_per_rev); a run's draw is rounded to a whole count."""
    from wmr_codegen.sensors.suite import counts_per_rev

    if isinstance(value, dict) or (isinstance(value, list) and len(value) != 2):
        raise InputError(file, key, f"a whole number or a range [lo, hi] of whole numbers (got {value!r})")
    lo, hi = (float(counts_per_rev(v, file, key)) for v in (value if isinstance(value, list) else [value, value]))
    if not lo <= hi:
        raise InputError(file, key, f"range [lo, hi] needs lo <= hi (got {value!r})")
    return Dist("uniform", lo, hi) if lo < hi else Dist("fixed", lo)


def row_sensors(row, suite):
    """The suite of one design row: `suite` with the row's sensors_<table>_<key> values, or None if it has none."""
    from wmr_codegen.sensors.suite import RUNTIME

    values = {f: float(row[f"sensors_{g}_{k}"]) for (g, k), f in RUNTIME.items() if f"sensors_{g}_{k}" in row}
    return suite.with_values(values) if values else None


def _unmodeled(vary: dict, f: str) -> dict[str, Dist]:
    """vary.unmodeled: absolute values of wmr_codegen.unmodeled's keys, in range like the robot table's."""
    from wmr_codegen import unmodeled as um

    group = table(vary.get("unmodeled", {}), f, "vary.unmodeled", um.KEYS)
    um.require_known(group, f)
    out = {}
    for key, unit, signed, bound in um.SPEC:
        if key not in group:
            continue
        key_name = f"vary.unmodeled.{key}"
        d = _dist(group[key], f, key_name, nonnegative=not signed, positive=key == "motor_top_speed")
        for x in ((d.a, d.b) if d.kind == "uniform" else (d.a,)):
            if abs(x) > bound:
                raise InputError(f, key_name, f"must be at most {bound:g} {unit} in magnitude (got {x:g})")
        if key == "motor_top_speed" and d.swept:
            raise InputError(f, key_name, "the controller's v_max derives from it: give one value, not a range")
        out[key] = d
    return out


def _knobs(value: Any, f: str) -> tuple[str, ...]:
    """`knobs`: names of wmr_codegen.controller.knobs.KNOBS, in that table's order."""
    from wmr_codegen.controller.knobs import KNOBS, check_names

    if not isinstance(value, list) or not all(isinstance(v, str) for v in value) or len(set(value)) != len(value):
        raise InputError(f, "knobs", f"must be a list of different knob names (got {value!r})"[:200])
    try:
        return check_names(value)
    except ValueError:
        raise InputError(f, "knobs", f"unknown knob(s) {sorted(set(value) - set(KNOBS))}; known: {', '.join(KNOBS)}"[:300]) from None


def spec_path(name_or_path: str | Path) -> Path:
    text = str(name_or_path)
    if text in PACKAGED:
        return data_path(f"sweeps/{text}.toml")
    return Path(text)


def load_spec(name_or_path: str | Path, param_keys: tuple[str, ...] | None = None) -> Spec:
    """A packaged spec by name (robustness, postures) or a SPEC.toml; every error names file and key."""
    from wmr_codegen.sim.scenario import packaged

    path = spec_path(name_or_path)
    f = str(path)
    t = read_toml(path)
    base = path.resolve().parent
    check_keys(t, ("scenario", "runs", "seed", "model", "duration", "rate", "chunk", "sensors", "controller", "vary", "success",
                   "tracking_bound", "knobs"), f,
               required=("scenario", "runs", "controller"))
    runs = check_runs(t["runs"], f, "runs")
    seed = seed_option(t.get("seed", 0), f, "seed")
    chunk = t.get("chunk", 50)
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise InputError(f, "chunk", f"must be a whole number of at least 1 (got {chunk!r})")
    names = t["scenario"] if isinstance(t["scenario"], list) else [t["scenario"]]
    if not names or len(names) > 16 or len(set(map(str, names))) != len(names):
        raise InputError(f, "scenario", f"a scenario or a list of 1 to 16 different ones (got {t['scenario']!r})"[:200])
    scenarios = tuple(_resolve(str(n), base, "scenarios/", packaged(), f, "scenario") for n in names)
    scenario = scenarios[0]
    model = None
    if "model" in t:
        if not isinstance(t["model"], str) or t["model"] == "":
            raise InputError(f, "model", f"must be the path of a directory 'wmr-codegen generate' wrote (got {t['model']!r})")
        mp = Path(str(t["model"]))
        mp = mp if mp.is_absolute() else base / mp
        if not (mp / "model_functions.py").is_file():
            raise InputError(f, "model", f"{mp} is not a directory written by 'wmr-codegen generate'")
        model = str(mp.resolve())
    ctrls = t["controller"]
    if not isinstance(ctrls, list) or not ctrls or not all(isinstance(c, dict) for c in ctrls):
        raise InputError(f, "controller", "must be one or more [[controller]] tables")
    controllers = []
    for i, c in enumerate(ctrls):
        key = f"controller[{i}]"
        check_keys(c, ("name", "config", "law"), f, prefix=f"{key}.", required=("name",))
        if not isinstance(c["name"], str) or not c["name"].strip() or len(c["name"]) > 80:
            # It labels the report's tables and figures: a string of at most 80 characters.
            raise InputError(f, f"{key}.name", f"must be a non-empty string of at most 80 characters (got {c['name']!r})"[:200])
        law = c.get("law")
        if law is not None and law not in ("proposed", "linear", "world"):
            raise InputError(f, f"{key}.law", f"must be proposed, linear or world (got {law!r})")
        cfg = _resolve(str(c.get("config", "controller_smooth.toml")), base, "", None, f, f"{key}.config")
        controllers.append(ControllerSpec(str(c["name"]), cfg, law))
    if len({c.name for c in controllers}) != len(controllers):
        raise InputError(f, "controller", "names must differ")
    vary = t.get("vary", {})
    if not isinstance(vary, dict):
        raise InputError(f, "vary", "must be a table")
    check_keys(vary, ("params", "slip_scale", "initial_pose", "tau_dist", "noise", "tau_max", "unmodeled", "sensors"), f, prefix="vary.")
    factors: dict[str, Dist] = {}
    params = table(vary.get("params", {}), f, "vary.params", param_keys or ("m_c", "I_c", "..."))
    if param_keys is not None:
        check_keys(params, param_keys, f, prefix="vary.params.")
    for k in params if param_keys is None else param_keys:
        if k in params:
            # a factor: positive, so that the parameter keeps its sign (a may be zero or negative)
            d = _dist(params[k], f, f"vary.params.{k}", positive=k != "a")
            factors[f"{k}_factor"] = d
    factors["slip_scale"] = _dist(vary.get("slip_scale", 1.0), f, "vary.slip_scale")
    for group, keys in (("initial_pose", POSE_KEYS), ("tau_dist", DIST_KEYS), ("noise", NOISE_KEYS)):
        group_table = table(vary.get(group, {}), f, f"vary.{group}", keys)
        check_keys(group_table, keys, f, prefix=f"vary.{group}.")
        for k in keys:
            if k in group_table:
                factors[f"{group}_{k}"] = _dist(group_table[k], f, f"vary.{group}.{k}", nonnegative=group == "noise")
    if "tau_max" in vary:
        factors["tau_max"] = _dist(vary["tau_max"], f, "vary.tau_max", nonnegative=True)
    factors.update(_unmodeled(vary, f))
    sensors = _sensors(t, base, f, vary)
    factors.update(_vary_sensors(vary, f, sensors))
    success_keys = ("max_abs_e", "max_abs_tau", "max_saturated_fraction", "max_tau_variation", "max_clipped_fraction")
    success = table(t.get("success", {}), f, "success", success_keys)
    check_keys(success, success_keys, f,
               prefix="success.", required=("max_abs_e", "max_abs_tau"))
    # a share of clipped samples may be required to be exactly 0; the other bounds must be positive
    pair = success.get("max_abs_e")
    if isinstance(pair, list):  # per component, [e_1, e_2] (the lab and field rows): kept as max_abs_e, max_abs_e_2
        if len(pair) != 2:
            raise InputError(f, "success.max_abs_e", f"is a bound or [e_1, e_2] (got {pair!r})")
        success = {**success, "max_abs_e": pair[0], "max_abs_e_2": pair[1]}
    def bound_of(k: str, v) -> float:
        try:
            return number(v, f, f"success.{k}", positive=k not in ("max_saturated_fraction", "max_clipped_fraction"), nonnegative=True,
                          bound=MAX_MAGNITUDE)
        except InputError as exc:  # the key the user wrote: max_abs_e_2 is max_abs_e's second entry
            if k.startswith("max_abs_e") and isinstance(pair, list):
                raise InputError(f, "success.max_abs_e", f"its {'second' if k.endswith('_2') else 'first'} entry {exc.reason}") from None
            raise

    success = {k: bound_of(k, v) for k, v in success.items()}
    duration = number(t["duration"], f, "duration", positive=True) if "duration" in t else None
    rate = number(t.get("rate", 1000.0), f, "rate", positive=True)
    from wmr_codegen.sim.scenario import tracking_bound

    bound = tracking_bound(t["tracking_bound"], f, "tracking_bound") if "tracking_bound" in t else None
    spec = Spec(path.stem, f, scenario, runs, seed, tuple(controllers), factors, success, model, duration, rate, chunk,
                sensors=sensors, scenarios=scenarios if len(scenarios) > 1 else (), tracking_bound=bound,
                knobs=_knobs(t.get("knobs", []), f))
    check_spec(spec, duration is not None, param_keys)
    return spec


def design(spec: Spec) -> dict[str, np.ndarray]:
    """One value per design point for every factor: scrambled Sobol over the swept ones.

    scipy.stats.qmc.Sobol(d, scramble=True, seed=spec.seed); the first `points`
    points of a 2^m sequence (m the smallest with 2^m >= points), so that the
    first N points are the same whatever the total.
    """
    from scipy.stats import qmc

    n = spec.points
    swept = spec.swept()
    cols: dict[str, np.ndarray] = {}
    if swept:
        m = max(0, math.ceil(math.log2(n)))
        u = qmc.Sobol(len(swept), scramble=True, seed=spec.seed).random_base2(m)[:n]
        u = np.clip(u, 1e-12, 1 - 1e-12)  # finite Gaussian tails
        for j, k in enumerate(swept):
            cols[k] = spec.factors[k].ppf(u[:, j])
    for k, d in spec.factors.items():
        if not d.swept:
            cols[k] = d.ppf(np.zeros(n))
    if SENSOR_COUNTS in cols:  # a whole number of counts: the column is what the run uses
        cols[SENSOR_COUNTS] = np.rint(cols[SENSOR_COUNTS])
    # The sensor noise of point i: the same for every controller (a paired comparison).
    cols["seed"] = np.array([int(np.random.SeedSequence([spec.seed, i]).generate_state(1)[0]) for i in range(n)], dtype=np.int64)
    return cols
