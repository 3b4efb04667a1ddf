"""Whether the replayed estimate tracks: replay's status, by simulate's estimator bound.

`ok` means it tracks, here as in `simulate` (sim.verdict): with ground truth in the log, the RMS
position error of the estimate over every sample with truth is within the bound the sensors
justify, sim.verdict.estimator_bound (ESTIMATOR_MARGIN times what holding the last fix errs by,
at least ESTIMATOR_FLOOR), for the truth's own speed. Otherwise the first of these that holds:

  stopped             the firmware refused a sample (wmr_estimator_step's WMR_ERR_INPUT or
                      WMR_ERR_KERNEL): the replay did not reach the log's end
  estimator_diverged  the estimate went non-finite (WMR_ERR_OUTPUT, or a non-finite estimate
                      of the CasADi step)
  fixes_not_fused     the firmware fused (or reset to) fewer than FUSED_SHARE_MIN of the fixes
                      placed on its grid, or none was placed: the estimate is dead reckoning, and
                      nothing of the fixes was tested
  no_truth            the log has no truth at any replayed sample: the error cannot be judged
  estimator_diverged  the RMS position error above the estimator bound

The exit status is simulate's (cli.common.exit_status): 0 ok, 1 stopped, 3 any other.
docs/DECISIONS.md, "Replay: its verdict and its limits", argues the thresholds.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from wmr_codegen.estimator.firmware import DECISION
from wmr_codegen.replay.engines import Replayed
from wmr_codegen.replay.grid import Grid
from wmr_codegen.sim.scenario import MAX_TRACKING_BOUND
from wmr_codegen.sim.verdict import estimator_bound

if TYPE_CHECKING:
    from wmr_codegen.sensors.suite import SensorSuite

STATUSES = ("ok", "stopped", "estimator_diverged", "fixes_not_fused", "no_truth")
# Below a tenth of the fixes used, the estimate is dead reckoning with an occasional fix. A
# consistent filter's gate loses 1e-6 of true fixes; a suite's outliers, their probability.
FUSED_SHARE_MIN = 0.1
# The truth's speed for the bound: a high quantile of its windowed speeds, not their maximum.
SPEED_QUANTILE = 0.95
WMR_ERR_OUTPUT = 2  # wmr_controller.h: the estimate would not be finite


def truth_speed(truth: np.ndarray, dt: float, window: float) -> float:
    """The truth's speed over `window` s: the SPEED_QUANTILE of the distances between two of its
    positions (2, n) `window` apart, over that time. It is what holding a fix for the window errs
    by (the estimator bound's target speed x (latency + gap)); a truth's noise does not inflate it
    as it would a difference of successive samples, and a wrong truth sample, which is an end of
    two such pairs only, does not set it (the largest distance did: one truth cell 50 m off
    raised the bound to 150 m and the replay said ok)."""
    p = truth[:2]
    n = p.shape[1]
    w = min(max(int(round(window / dt)), 1), n - 1)
    if w < 1:
        return 0.0
    d = np.hypot(p[0, w:] - p[0, :-w], p[1, w:] - p[1, :-w])
    d = d[np.isfinite(d)]
    return float(np.quantile(d, SPEED_QUANTILE)) / (w * dt) if d.size else 0.0


def judge(summary: dict, res: Replayed, grid: Grid, suite: SensorSuite) -> dict:
    """status, message, estimator_bound and truth_speed of a replay (the module docstring).
    summary: its figures (rms_position_error, error_samples, fixes_placed, fixes_in_log); suite: the
    sensors as the log has them (the latency the log's fixes measure, not the one the firmware was
    told: a --latency of 0.5 s on a 7 ms log said ok at 0.26 m, the bound grown with the option)."""
    meas, report, truth, dt = res.meas, res.report, grid.truth, grid.dt
    out: dict = {"estimator_bound": None, "truth_speed": None}
    used = int(np.sum((report[4] == DECISION["fused"]) | (report[4] == DECISION["reset"])))
    placed, in_log = summary.get("fixes_placed", 0), summary.get("fixes_in_log", 0)
    rms = summary.get("rms_position_error")
    bound = None
    if truth is not None and summary.get("error_samples", 0) > 0:
        gap = 1.0 / (suite.fix_rate * (1.0 - suite.fix_dropout))
        speed = truth_speed(truth[:, : meas.shape[1]], dt, suite.fix_latency + gap)
        # Never above the largest tracking bound (sim.scenario.MAX_TRACKING_BOUND): an estimate a metre
        # off does not track, whatever the sensors (a fix rate of 1e-6 Hz justified 2.3e6 m).
        bound = min(estimator_bound(suite, speed), MAX_TRACKING_BOUND)
        out.update(estimator_bound=bound, truth_speed=speed)
    versus = "" if bound is None else (f"the estimate's RMS position error {rms:.3g} m is {'within' if rms <= bound else 'above'} "
                                       f"the {bound:.3g} m the {suite.name} sensors justify")

    def verdict(s: str, message: str) -> dict:
        return {**out, "status": s, "message": message}

    stopped_at = res.stopped_at
    if stopped_at is not None and res.status != WMR_ERR_OUTPUT:
        return verdict("stopped", f"wmr_estimator_step returned {res.status} at sample {stopped_at} (t = {grid.t[stopped_at]:.6g} s)")
    if stopped_at is not None or not np.all(np.isfinite(meas)):
        k = stopped_at if stopped_at is not None else int(np.argmax(~np.all(np.isfinite(meas), axis=0)))
        return verdict("estimator_diverged", f"the estimate went non-finite at sample {k} (t = {grid.t[k]:.6g} s)")
    if placed == 0 or used < FUSED_SHARE_MIN * placed:
        where = f"{placed} of the log's {in_log} fixes on the grid" if placed else f"none of the log's {in_log} fixes on the grid"
        return verdict("fixes_not_fused", f"{used} fixes fused (or reset to), {where}: the estimate is dead reckoning"
                       + (f"; {versus}" if versus else ""))
    if bound is None:
        return verdict("no_truth", f"the log has no truth at the replayed samples: the estimate's error cannot be judged "
                       f"({used} of {placed} fixes fused or reset to)")
    if not rms <= bound:  # NaN and inf are off too
        return verdict("estimator_diverged", versus)
    return verdict("ok", versus)
