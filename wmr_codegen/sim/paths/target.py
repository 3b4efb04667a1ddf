"""The path forms of a scenario's [target] and their timing.

    [target]                          [target]
    waypoints = [[0, 0], [4, 0], ...]  file = "aisle.csv"     # x,y: waypoints; t,x,y: timed poses
    closed = true                     speed = 0.5
    speed = 0.5                       # m/s, cruise
    radius = 0.5                      # m, the tightest radius of a rounded corner

Waypoints are untimed (`WaypointPath`): `time_waypoints` smooths them (paths.geometry), times them
with the speed profile the robot allows (paths.profile) and returns the reference as a cubic
B-spline of time (paths.spline). Timed poses are the reference already: the natural cubic spline
through them, as given.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wmr_codegen.errors import InputError
from wmr_codegen.sim.paths.files import MAX_COORDINATE, MAX_PATH_POINTS, read_path_csv
from wmr_codegen.sim.paths.geometry import MAX_TURN_DEG, smooth_polyline, turn_angles
from wmr_codegen.sim.paths.profile import PathLimits, profile
from wmr_codegen.sim.paths.spline import TimedPath, interpolate, schoenberg
from wmr_codegen.tomlio import check_keys, number

PATH_KEYS = ("waypoints", "file", "closed", "speed", "radius")
DEFAULT_RADIUS = 0.5  # m
# Two waypoints closer than this are one point said twice (a segment of no length has no heading).
DUPLICATE_M = 1e-6
# The knot spacing of the timed reference: it turns the profile's steps of acceleration into ramps
# over 4 spacings, bounding the jerk, and moves the path by about spacing^2 |p''| / 6 (docs/DECISIONS.md).
KNOT_SPACING_S = 0.1
# The reference is timed this far past the run's end (the feasibility check's last instants, a margin).
HORIZON_MARGIN_S = 1.0


@dataclass(frozen=True)
class WaypointPath:
    """Waypoints (m) to be smoothed and timed for a robot (time_waypoints); not yet a reference."""

    points: tuple[tuple[float, float], ...]
    closed: bool
    speed: float
    radius: float
    source: str = field(default="", compare=False)
    symbolic = "none"

    def _untimed(self, *_args, **_kw):
        raise ValueError(f"the waypoint path of {self.source or 'this scenario'} is not timed yet: "
                         "time it for the robot first (wmr_codegen.sim.scenario.time_scenario)")

    values = ref = ref_acc = _untimed


def check_points(points: np.ndarray, closed: bool, file: str, key) -> None:
    """Enough waypoints, no point said twice in a row, no turn that doubles back. key(i) names point i."""
    need = 3 if closed else 2
    if len(points) < need:
        raise InputError(file, key(None), f"needs at least {need} waypoints for {'a closed' if closed else 'an open'} path "
                         f"(got {len(points)})")
    step = np.hypot(*np.diff(points, axis=0).T)
    for i in np.flatnonzero(step < DUPLICATE_M)[:1]:
        raise InputError(file, key(i + 1), f"the same point as the one before it ({points[i + 1, 0]:g}, {points[i + 1, 1]:g}): "
                         "a segment of no length has no heading")
    if closed and math.hypot(*(points[0] - points[-1])) < DUPLICATE_M:
        raise InputError(file, key(len(points) - 1), "the same point as the first: closed = true joins the last waypoint to "
                         "the first itself; drop the repeated point")
    _, _, turns = turn_angles(points, closed)
    offset = 0 if closed else 1
    for j in np.flatnonzero(np.abs(turns) >= np.radians(MAX_TURN_DEG))[:1]:
        raise InputError(file, key(j + offset), f"the path turns back by {np.degrees(abs(turns[j])):.1f} degrees here "
                         f"(at most {MAX_TURN_DEG:g}): add a waypoint, so that the U-turn has two corners")


def load_path_target(tbl: dict, file: str, base: Path) -> WaypointPath | TimedPath:
    """The path form of a scenario's [target] table (module docstring); files relative to the TOML's folder."""
    check_keys(tbl, PATH_KEYS, file, prefix="target.")
    if ("waypoints" in tbl) == ("file" in tbl):
        raise InputError(file, "target", "give either waypoints or file (a CSV of x,y or t,x,y), or [target.x] and "
                         "[target.y] (the harmonic form)")
    if "file" in tbl:
        if not isinstance(tbl["file"], str) or not tbl["file"]:
            raise InputError(file, "target.file", f"must be the path of a CSV file (got {tbl['file']!r})")
        csv = Path(tbl["file"]) if Path(tbl["file"]).is_absolute() else base / tbl["file"]
        form, rows, lines = read_path_csv(csv)
        if form == "timed poses":
            for k in ("closed", "speed", "radius"):
                if k in tbl:
                    raise InputError(file, f"target.{k}", f"applies to waypoints; {csv} holds timed poses (t,x,y), "
                                     "which are followed as given")
            return timed_poses(rows, str(csv), lines)
        points, src = rows, str(csv)
        where = lambda i: None if i is None else f"line {lines[i]}"  # noqa: E731
    else:
        raw = tbl["waypoints"]
        if not isinstance(raw, list) or len(raw) > MAX_PATH_POINTS:
            raise InputError(file, "target.waypoints", f"must be a list of at most {MAX_PATH_POINTS} [x, y] pairs")
        pts = []
        for i, p in enumerate(raw):
            if not isinstance(p, list) or len(p) != 2:
                raise InputError(file, f"target.waypoints[{i}]", f"must be a pair [x, y] (got {p!r})")
            pts.append([number(v, file, f"target.waypoints[{i}]", bound=MAX_COORDINATE) for v in p])
        points, src = np.array(pts, dtype=float).reshape(-1, 2), file
        where = lambda i: "target.waypoints" if i is None else f"target.waypoints[{i}]"  # noqa: E731
    closed = tbl.get("closed", False)
    if not isinstance(closed, bool):
        raise InputError(file, "target.closed", f"must be true or false (got {closed!r})")
    if "speed" not in tbl:
        raise InputError(file, "target.speed", "missing: the cruise speed (m/s) of the tracked point along the path")
    speed = number(tbl["speed"], file, "target.speed", positive=True, bound=MAX_COORDINATE)
    radius = number(tbl.get("radius", DEFAULT_RADIUS), file, "target.radius", positive=True, bound=MAX_COORDINATE)
    check_points(points, closed, src, where)
    return WaypointPath(tuple(map(tuple, points.tolist())), closed, speed, radius, source=src)


def timed_poses(rows: np.ndarray, file: str, lines: list[int]) -> TimedPath:
    """The natural cubic spline through timed poses (t, x, y): t from 0, strictly increasing."""
    if len(rows) < 2:
        raise InputError(file, None, f"needs at least 2 timed poses (got {len(rows)})")
    t = rows[:, 0]
    if t[0] != 0.0:
        raise InputError(file, f"line {lines[0]}", f"the first pose must be at t = 0 (got {t[0]:g}): the run starts there")
    for i in np.flatnonzero(np.diff(t) <= 0)[:1]:
        raise InputError(file, f"line {lines[i + 1]}", f"t = {t[i + 1]:g} is not after the pose before it (t = {t[i]:g}): "
                         "times must increase")
    knots, coeffs = interpolate(t, rows[:, 1:])
    return TimedPath(knots, coeffs, float(t[-1]), origin=file, facts={"form": "timed poses", "poses": int(len(rows))})


def time_waypoints(path: WaypointPath, limits: PathLimits, horizon: float) -> TimedPath:
    """The reference along the smoothed waypoints, timed by the profile `limits` allow, on [0, horizon].

    The target rests at the first point until 2 knot spacings, so that the spline starts at rest
    exactly; a closed path is followed lap after lap, an open one stops at its end and stays."""
    curve = smooth_polyline(np.array(path.points, dtype=float), path.closed, path.radius)
    h = KNOT_SPACING_S
    end = horizon + HORIZON_MARGIN_S
    cap = min(limits.speed, limits.wheel_speed)
    distance = curve.lap * (math.floor(cap * end / curve.lap) + 2) if path.closed else curve.lap
    law = profile(curve, limits, distance, stop_at_end=not path.closed)
    start = 2 * h

    def along(times: np.ndarray) -> np.ndarray:
        return curve.evaluate(law.at(times - start))["p"].T

    count = int(math.ceil(end / h)) + 5
    knots, coeffs = schoenberg(along, -2 * h, h, count)
    geo = curve.evaluate(np.linspace(0.0, curve.lap, 20001))
    facts = {"form": "waypoints", "waypoints": len(path.points), "closed": path.closed, "lap_m": curve.lap,
             "tightest_radius_m": float(1 / np.max(np.abs(geo["kappa"]))) if np.any(geo["kappa"]) else math.inf,
             "arrives_s": None if path.closed else float(law.t[-1] + start), "limits": limits.to_dict()}
    return TimedPath(knots, coeffs, end, origin=path.source, facts=facts)
