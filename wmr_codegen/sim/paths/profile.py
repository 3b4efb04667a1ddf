"""The speed profile of a path: as fast as its cruise speed, the robot's top speed and its torque allow.

The robot's ratings (a top wheel speed and a torque per wheel) come from `robot_ratings`, the one
place to repoint when the robot's table carries ratings of its own. From them and the nominal
model (M of (5), r, b), `path_limits` derives what the tracked point P may do:

    speed            v <= SPEED_SHARE r v_wheel / (1 + b |kappa|)   (the outer wheel of a turn, no slip)
    acceleration     |p''| <= a_max = TORQUE_SHARE tau r / (M11 + M12)          (the forward mode of M)
    turning rate     |omega'| <= alpha_max = TORQUE_SHARE tau r / (b (M11 - M12))  (the turning mode)

with omega = v kappa. |p''| holds the tangential and the lateral (v^2 kappa) acceleration together
(a friction circle); the turning rate omega' = a_t kappa + v^2 dkappa/dsigma bounds how fast the
path may enter a corner. The profile is the usual forward-backward integration of v^2 over arc
length (from rest at the start; an open path ends at rest), each step with the acceleration the
limits leave at that speed. docs/DECISIONS.md, "Paths as data", gives the shares and why.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from wmr_codegen.sim.paths.geometry import Curve

SPEED_SHARE = 0.8  # of the top wheel speed: the rest is the slips' and the loop's corrections
TORQUE_SHARE = 0.05  # of the torque limit: what the path's own accelerations may ask of each wheel
LATERAL_SHARE = 0.8  # of a_max (and alpha_max) that the speed limit of a curve may use, so that it can still brake
GRID_STEP = 0.01  # m, the arc-length grid of the profile (finer in short corners)
MIN_GRID_POINTS_PER_CORNER = 50


@dataclass(frozen=True)
class Ratings:
    """What the robot can do: its top wheel speed (rad/s) and torque per wheel (N m); 0 = unrated."""

    wheel_speed: float
    torque: float


def robot_ratings(params: Mapping[str, float], config, tau_max: float) -> Ratings:
    """The robot's ratings a path is timed against.

    Until the robot's table carries a top wheel speed and a torque limit of its own, they are the
    controller configuration's wheel-speed bound guard.v_max (0.9 x motor_top_speed when the table
    has one: wmr_codegen.controller.robot.robot_config) and the run's actuator limit tau_max."""
    return Ratings(float(config.v_max), float(tau_max))


@dataclass(frozen=True)
class PathLimits:
    """What the tracked point may do (module docstring); b for the turn's outer wheel."""

    speed: float  # m/s, the path's own cruise speed
    wheel_speed: float  # m/s at the rim: SPEED_SHARE r v_wheel (inf when unrated)
    b: float
    a_max: float  # m/s^2
    alpha_max: float  # rad/s^2

    def speed_limit(self, kappa: np.ndarray, dkappa: np.ndarray) -> np.ndarray:
        """The fastest P may pass each point: cruise, the outer wheel, the lateral acceleration, the turning rate."""
        k, dk = np.abs(kappa), np.abs(dkappa)
        with np.errstate(divide="ignore"):
            lateral = np.sqrt(LATERAL_SHARE * self.a_max / k)
            turning = np.sqrt(LATERAL_SHARE * self.alpha_max / dk)
        return np.minimum.reduce([np.full_like(k, self.speed), self.wheel_speed / (1 + self.b * k), lateral, turning])

    def acceleration(self, v: float, kappa: float, dkappa: float) -> float:
        """The tangential acceleration left at speed v: inside the friction circle and the turning rate."""
        a = np.sqrt(max(self.a_max**2 - (v * v * kappa) ** 2, 0.0))
        if kappa != 0.0:
            a = min(a, max(self.alpha_max - v * v * abs(dkappa), 0.0) / abs(kappa))
        return a

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def path_limits(ratings: Ratings, params: Mapping[str, float], M: np.ndarray, speed: float) -> PathLimits:
    """The limits of the module docstring for a robot (params, nominal M) rated `ratings`.

    A robot without a torque rating (tau_max = 0: no actuator limit) has no acceleration bound
    from it; the caller refuses to time a path then (the scenario must state a limit)."""
    r, b = float(params["r"]), float(params["b"])
    rim = SPEED_SHARE * r * ratings.wheel_speed if ratings.wheel_speed > 0 else np.inf
    forward, turning = float(M[0, 0] + M[0, 1]), float(M[0, 0] - M[0, 1])
    budget = TORQUE_SHARE * ratings.torque
    return PathLimits(float(speed), float(rim), b, budget * r / forward, budget * r / (b * turning))


@dataclass(frozen=True)
class TimeLaw:
    """sigma(t) on the grid: arc lengths, speeds and the times the profile reaches them."""

    sigma: np.ndarray
    v: np.ndarray
    t: np.ndarray

    def at(self, times: np.ndarray) -> np.ndarray:
        """sigma at `times` (constant acceleration in v^2 between grid points: exact for the profile);
        0 before the start, the end of the path after it."""
        times = np.asarray(times, dtype=float)
        i = np.clip(np.searchsorted(self.t, times, side="right") - 1, 0, self.t.size - 2)
        ds = self.sigma[i + 1] - self.sigma[i]
        v0, v1 = self.v[i], self.v[i + 1]
        a = (v1**2 - v0**2) / (2 * ds)
        tau = np.clip(times - self.t[i], 0.0, self.t[i + 1] - self.t[i])
        s = self.sigma[i] + v0 * tau + a * tau**2 / 2
        s = np.minimum(s, self.sigma[i + 1])
        return np.where(times <= self.t[0], self.sigma[0], np.where(times >= self.t[-1], self.sigma[-1], s))


def profile(curve: Curve, limits: PathLimits, distance: float, stop_at_end: bool) -> TimeLaw:
    """The time law over `distance` metres of the curve (several laps of a closed one), from rest."""
    w = min([p.length for p in curve.pieces if p.theta != 0.0] or [np.inf])
    step = min(GRID_STEP, w / MIN_GRID_POINTS_PER_CORNER)
    n = max(int(np.ceil(distance / step)), 1)
    sigma = np.linspace(0.0, distance, n + 1)
    geo = curve.evaluate(sigma)
    kappa, dkappa = geo["kappa"], geo["dkappa"]
    vlim = limits.speed_limit(kappa, dkappa)
    vlim[0] = 0.0
    if stop_at_end:
        vlim[-1] = 0.0
    ds = np.diff(sigma)
    v = vlim.copy()
    for i in range(n):  # forward: accelerate as the limits allow
        a = limits.acceleration(v[i], kappa[i], dkappa[i])
        v[i + 1] = min(v[i + 1], np.sqrt(v[i] ** 2 + 2 * a * ds[i]))
    for i in range(n - 1, -1, -1):  # backward: brake in time for what comes
        a = limits.acceleration(v[i + 1], kappa[i + 1], dkappa[i + 1])
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * a * ds[i]))
    mean = v[1:] + v[:-1]
    if np.any(mean <= 0):
        at = sigma[1:][mean <= 0][0]
        raise ValueError(f"the path cannot be timed: the limits allow no speed at {at:.3g} m along it")
    t = np.concatenate([[0.0], np.cumsum(2 * ds / mean)])
    return TimeLaw(sigma, v, t)
