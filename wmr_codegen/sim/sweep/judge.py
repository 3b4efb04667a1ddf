"""What a sweep's rows mean: the stated success criterion, feasibility (sim.feasibility), the spec resolved."""
from __future__ import annotations

import numpy as np

from wmr_codegen.errors import InputError
from wmr_codegen.sim.scenario import status_bound_of  # noqa: F401 (part of this module's API)
from wmr_codegen.sim.sweep.spec import Spec, load_spec


def status_bound(spec: dict) -> tuple[float, float]:
    """The tracking bound of a row's status (Spec.status_bound, from the spec's JSON)."""
    return status_bound_of(spec.get("tracking_bound"), spec["success"])


def finished(df):
    """Rows whose run reached its end (every sample finite): the `finished` column."""
    return df["finished"].astype(bool)


def success(df, spec: Spec):
    """The stated criterion: the run reached its end, and its steady-state max|e| and peak |tau| (and
    saturation, tau variation) are under the spec's own bounds. Not the status: that is the tracking
    verdict against the spec's tracking bound (sim.verdict), and says why a row does not track."""
    s = spec.success
    ok = finished(df) & df["steady_state_max_abs_e_1"].notna()
    ok &= df["steady_state_max_abs_e_1"] <= s["max_abs_e"]
    ok &= df["steady_state_max_abs_e_2"] <= s.get("max_abs_e_2", s["max_abs_e"])
    ok &= np.maximum(df["steady_state_peak_abs_tau_R"], df["steady_state_peak_abs_tau_L"]) <= s["max_abs_tau"]
    if "max_saturated_fraction" in s:
        sat = df["steady_state_saturated_fraction"].astype(float).fillna(0.0)
        ok &= sat <= s["max_saturated_fraction"]
    if "max_tau_variation" in s:
        ok &= np.maximum(df["tau_variation_R"], df["tau_variation_L"]) <= s["max_tau_variation"]
    if "max_clipped_fraction" in s:  # the whole run, the transient too
        ok &= df["clipped_fraction"].astype(float).fillna(0.0) <= s["max_clipped_fraction"]
    return ok


# Verdicts by run, within a process: every controller of a spec runs the same design points, and
# the verdict does not depend on the controller but through v_max (part of the key).
_VERDICTS: dict[tuple, object] = {}  # -> sim.feasibility.Feasibility
_MAX_VERDICTS = 1 << 16


def _verdict_key(sc, model, plant: dict, run, unmodeled, v_max: float) -> tuple:
    return (sc, model.source, tuple(sorted(plant.items())), float(run.slip_scale), float(run.initial_pose[2]),
            float(run.tau_max), tuple(map(float, run.tau_dist)), tuple(sorted((unmodeled or {}).items())), float(v_max))


def feasibility_columns(model, ctl, sc, runs, with_verdicts: bool = False):
    """`feasible` (sim.feasibility: can any controller bounded like this one track this run?), the wheel
    speed and the share of the torque available that perfect tracking needs, one dict per run; with
    with_verdicts, (those dicts, the Feasibility of each run)."""
    from wmr_codegen.sim import feasibility

    out: list = [None] * len(runs)
    plants = [{**model.params, **(r.params or {})} for r in runs]
    unmod = [model.unmodeled if r.unmodeled is None else r.unmodeled for r in runs]
    from wmr_codegen.ratings import robot_limits

    limits = [robot_limits(ctl.config, r.tau_max) for r in runs]  # the robot's ratings, as simulate takes them
    v_max = limits[0].wheel_speed if runs else 0.0
    keys = [_verdict_key(sc, model, p, r, u, v_max) for p, r, u in zip(plants, runs, unmod)]
    groups: dict[tuple, list[int]] = {}
    for j, p in enumerate(plants):  # the geometry (r, b, c) is shared by the runs of one assessment
        if keys[j] in _VERDICTS:
            out[j] = _VERDICTS[keys[j]]
            continue
        groups.setdefault((p["r"], p["b"], p["c"]), []).append(j)
    if len(_VERDICTS) > _MAX_VERDICTS:
        _VERDICTS.clear()
    for idx in groups.values():
        verdicts = feasibility.assess(sc, model, [plants[j] for j in idx], [runs[j].slip_scale for j in idx],
                                      [runs[j].initial_pose[2] for j in idx], [limits[j].torque for j in idx],
                                      [runs[j].tau_dist for j in idx], [unmod[j] for j in idx], v_max)
        for j, v in zip(idx, verdicts):
            out[j] = _VERDICTS[keys[j]] = v
    columns = [{"feasible": v.feasible, "feasible_wheel_speed": v.wheel_speed, "feasible_torque_share": v.torque_share}
               for v in out]
    return (columns, out) if with_verdicts else columns


def load_model(path: str | None):
    """Model.load, once per directory and version of its model: a sweep sets up each controller, and a
    search each trial, on the same model."""
    from pathlib import Path

    from wmr_codegen.model import Model, packaged_generated_dir
    from wmr_codegen.sim.plant import MODULE

    d = Path(path) if path is not None else packaged_generated_dir()
    try:
        stamp = (str(d.resolve()), *((st.st_mtime_ns, st.st_size, st.st_ino) for st in ((d / MODULE).stat(), (d / "manifest.json").stat())))
    except OSError:
        return Model.load(path)  # its own error
    if stamp not in _MODELS:
        _MODELS.clear()
        _MODELS[stamp] = Model.load(path)
    return _MODELS[stamp]


_MODELS: dict = {}


def resolve_spec(spec, runs: int | None = None) -> Spec:
    """A Spec from a name, path or Spec, checked against the model's parameter keys."""
    sp = spec if isinstance(spec, Spec) else load_spec(spec)
    keys = tuple(load_model(sp.model).params)
    if not isinstance(spec, Spec):
        sp = load_spec(spec, param_keys=keys)
    if runs is not None:
        if runs < 1:
            raise InputError("command line", "--runs", f"must be at least 1 (got {runs})")
        sp = sp.with_runs(runs)
    return sp
