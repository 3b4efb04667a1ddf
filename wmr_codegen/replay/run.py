"""`replay`: the firmware's own estimator over a recorded log, and what it made of it.

A log (replay.log: CSV; replay.ros: MCAP or rosbag2) is put on the control grid (replay.grid)
and run through the firmware of the sensors' configuration (estimator.firmware: the kind, the
fix latency in samples and whether fixes carry a heading; the sensors' figures and the
estimator's settings of the controller TOML's [estimator] table are its parameters), by one of
replay.engines. The result: the estimate of every sample, the fix reports (innovation, NIS,
the gate's decision), with ground truth the RMS errors and the NEES, and the chi-square checks
of replay.consistency.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wmr_codegen.errors import InputError
from wmr_codegen.replay.engines import ENGINES, Replayed
from wmr_codegen.replay.grid import Grid, infer_rate, on_grid
from wmr_codegen.replay.log import SensorLog
from wmr_codegen.replay.verdict import judge


@dataclass
class Replay:
    log: SensorLog
    grid: Grid
    result: Replayed
    summary: dict
    kind: str


def initial_pose(log: SensorLog, grid: Grid, given) -> tuple[tuple[float, float, float], str]:
    """The pose the firmware starts from: given, else the truth at the first sample, else the first fix."""
    if given is not None:
        return tuple(float(v) for v in given), "given"
    if grid.truth is not None and np.all(np.isfinite(grid.truth[:, 0])):
        return tuple(float(v) for v in grid.truth[:, 0]), "truth at the first sample"
    if log.fixes.n:
        x, y, th = log.fixes.values[0]
        return (float(x), float(y), 0.0 if np.isnan(th) else float(th)), "first fix" + ("" if log.fix_heading else " (heading 0)")
    return (0.0, 0.0, 0.0), "origin (no fix, no truth)"


def replay(log: SensorLog, suite, *, kind: str = "ekf", engine: str = "float", rate: float | None = None,
           latency: float | str | None = None, timing: str = "measured", settings: dict | None = None, model=None,
           pose0=None) -> Replay:
    """Run the firmware over `log`. suite: the sensors' SensorSuite (its figures, its latency and
    whether its fixes carry a heading); latency: seconds, "median" (the log's median fix delay) or
    None (the suite's); settings: the estimator's ([estimator] table), over the defaults."""
    from wmr_codegen.estimator.firmware import DECISION, build_firmware, settings_values
    from wmr_codegen.estimator.functions import load_functions
    from wmr_codegen.estimator.settings import SETTINGS
    from wmr_codegen.model import Model
    from wmr_codegen.replay import consistency, engines
    from wmr_codegen.sensors import stage

    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES} (got {engine!r})")
    m = model if isinstance(model, Model) else Model.load(model)
    rate_given = rate is not None
    rate = infer_rate(log) if rate is None else float(rate)
    if latency is None:
        lat_s = suite.fix_latency
    elif latency == "median":
        lat_s = log.median_fix_delay if log.fixes.n else 0.0
    else:
        lat_s = float(latency)
    import dataclasses

    firmware_suite = dataclasses.replace(suite, fix_latency=lat_s)
    try:
        L = firmware_suite.latency_samples(rate)
    except InputError as exc:
        # The suite's latency is to blame only when neither number came from the caller.
        if latency is not None or rate_given:
            option = " and ".join(o for o, given in (("--latency", latency is not None), ("--rate", rate_given)) if given)
            raise InputError("command line", option, exc.reason) from None
        raise
    heading = suite.fix_heading_sigma > 0  # a log's headings are not fused when the suite's fixes have none
    try:
        grid = on_grid(log, rate, L, timing)
    except OverflowError as exc:
        raise InputError(log.source, "t", f"{exc.args[0]:.3g} samples at {rate:g} Hz, above the limit of 1e+07 (lower the rate "
                         "or split the log)") from None
    if heading and not log.fix_heading and log.fixes.n:
        raise InputError(log.source, "fix_theta", f"the suite {suite.name!r} fuses a heading (fixes.heading_sigma > 0) but the "
                         "log's fixes have none: give --sensors a suite with heading_sigma = 0")
    fw = build_firmware(load_functions(m.source).functions, kind, L, heading)
    merged = dict(zip(SETTINGS, settings_values(settings).tolist(), strict=True))
    pose, pose_from = initial_pose(log, grid, pose0)
    if engine == "casadi":
        res = engines.run_casadi(fw, grid.frames, firmware_suite, rate, pose, merged, m)
    else:
        params = stage.firmware_param_values(firmware_suite, rate, merged)
        res = engines.run_c(fw, engine, grid.frames, grid.dt, pose, params, m.params, merged, Path(m.source) / "c")
    n_done = res.meas.shape[1]
    rep = res.report
    seen = rep[4] >= 0
    dof = 3 if heading else 2
    summary = {"log": log.source, "format": log.facts.get("format"), **{k: v for k, v in log.facts.items() if k != "format"},
               "engine": res.engine, "estimator": kind, "sensors": suite.name, "latency_samples": L, "latency_s": lat_s,
               "heading_fix": heading, "initial_pose": list(pose), "initial_pose_from": pose_from, **grid.facts,
               "status": None, "message": None, "samples_replayed": n_done,
               "fixes_fused": int(np.sum(rep[4] == DECISION["fused"])), "fixes_rejected": int(np.sum(rep[4] == DECISION["rejected"])),
               "resets": int(np.sum(rep[4] == DECISION["reset"])), "settings": merged,
               **consistency.nis_figures(rep[3, seen], dof)}
    if grid.truth is not None:
        truth = grid.truth[:, :n_done]
        summary.update(consistency.rms_errors(res.meas, truth))
        # The EKF's estimate is of L samples ago: compare it with the truth of that time.
        ekf_truth = np.full_like(truth, np.nan)
        ekf_truth[:, L:] = truth[:, : n_done - L] if n_done > L else ekf_truth[:, L:]
        with_truth = np.all(np.isfinite(ekf_truth), axis=0) & np.all(np.isfinite(res.xi[:3]), axis=0)
        undefined = int(np.sum(with_truth & ~consistency.positive_definite(pose_covariance(res), engine_eps(res))))
        summary.update(consistency.nees_figures(pose_nees(res, ekf_truth), undefined))
    # The bound is what both the firmware and the log justify: the smaller of the latency the firmware
    # was given and the delay the log's fixes measure (arrival - fix_time). Either alone can be wrong
    # and would widen the bound with the very error it causes: a --latency of 0.5 s on a 7 ms log, or
    # a log whose fix clock is 0.4 s off (both said ok at 0.26-0.8 m).
    measured = log.median_fix_delay if log.fixes.n else lat_s
    summary.update(judge(summary, res, grid, dataclasses.replace(suite, fix_latency=min(lat_s, measured))))
    return Replay(log, grid, res, summary, kind)


def pose_covariance(res: Replayed) -> np.ndarray:
    """(n, 3, 3): the EKF's pose block of P."""
    d, o = res.P_diag[:3], res.P_pose_off
    P = np.empty((d.shape[1], 3, 3))
    P[:, 0, 0], P[:, 1, 1], P[:, 2, 2] = d
    P[:, 0, 1] = P[:, 1, 0] = o[0]
    P[:, 0, 2] = P[:, 2, 0] = o[1]
    P[:, 1, 2] = P[:, 2, 1] = o[2]
    return P


def engine_eps(res: Replayed) -> float:
    """The machine epsilon of the engine's arithmetic: float32 for the float C, double otherwise."""
    return float(np.finfo(np.float32 if res.engine == "float" else np.float64).eps)


def pose_nees(res: Replayed, ekf_truth: np.ndarray) -> np.ndarray:
    from wmr_codegen.replay.consistency import nees

    return nees(res.xi[:3].copy(), pose_covariance(res), ekf_truth, engine_eps(res))
