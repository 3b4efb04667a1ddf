"""The timed reference: [x_D, y_D](t) as a cubic B-spline of time, the same function for every executor.

numpy (scipy's BSpline) evaluates it for the loop's reference stream and for feasibility;
CasADi's `bspline` on the same knots and coefficients gives it, and its derivatives, as
expressions of t for the continuous mode. Cubic: the reference is C2 with a bounded third
derivative, the least the controller needs (docs/DECISIONS.md, "Paths as data").
"""
from __future__ import annotations

import functools
import hashlib

import casadi as ca
import numpy as np
from scipy.interpolate import BSpline, make_interp_spline

DEGREE = 3
# How far past its horizon a path may be evaluated (its last polynomial piece continued): the
# feasibility check's last RK4 stages reach half a step beyond the run.
OVERRUN_S = 0.1


class TimedPath:
    """A cubic B-spline of time (knots, coefficients (n, 2)) defined on [0, horizon]."""

    symbolic = "MX"  # CasADi's bspline takes MX only

    def __init__(self, knots: np.ndarray, coeffs: np.ndarray, horizon: float, origin: str = "", facts: dict | None = None):
        self.knots = np.ascontiguousarray(knots, dtype=float)
        self.coeffs = np.ascontiguousarray(coeffs, dtype=float).reshape(-1, 2)
        self.horizon = float(horizon)
        self.origin, self.facts = origin, dict(facts or {})
        h = hashlib.sha256(f"cubic B-spline of time, degree {DEGREE}\0".encode())
        for a in (self.knots, self.coeffs):
            h.update(a.tobytes())
        self.digest = h.hexdigest()

    def __eq__(self, other) -> bool:
        return isinstance(other, TimedPath) and other.digest == self.digest and other.horizon == self.horizon

    def __hash__(self) -> int:
        return hash(self.digest)

    def __repr__(self) -> str:
        return f"TimedPath({self.origin or 'spline'}, {len(self.coeffs)} coefficients, {self.horizon:g} s, sha256 {self.digest[:12]})"

    @functools.cached_property
    def _splines(self) -> tuple[BSpline, BSpline, BSpline]:
        s = BSpline(self.knots, self.coeffs, DEGREE, extrapolate=True)
        return s, s.derivative(1), s.derivative(2)

    def values(self, t, order: int = 0) -> np.ndarray:
        """The position (order 0), velocity (1) or acceleration (2) at times t: (2, n); outside
        [0, horizon + OVERRUN_S], an error."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if t.size and (t.min() < 0 or t.max() > self.horizon + OVERRUN_S):
            raise ValueError(f"the path is timed on [0, {self.horizon:g}] s, asked at t = {t.min():g} ... {t.max():g} s")
        return np.asarray(self._splines[order](t), dtype=float).T

    def expr(self, t: ca.MX, order: int = 0) -> ca.MX:
        """[x, y] or its order-th derivative as a CasADi expression of t (MX)."""
        s = self._splines[order]
        n = len(s.t) - s.k - 1  # scipy pads a derivative's coefficients; CasADi takes exactly these
        return ca.vertcat(*(ca.bspline(t, ca.DM(s.c[:n, j]).T, [list(s.t)], [s.k], 1, {}) for j in range(2)))

    def ref(self, t) -> ca.MX:
        return ca.vertcat(self.expr(t, 0), self.expr(t, 1))

    def ref_acc(self, t) -> ca.MX:
        return self.expr(t, 2)

    def start(self) -> tuple[np.ndarray, float]:
        """The position at t = 0 and the heading of the path as it leaves it."""
        p0 = self.values(0.0)[:, 0]
        t = np.linspace(0.0, self.horizon, 4001)
        moved = np.hypot(*(self.values(t) - p0[:, None])) > 1e-9
        if not moved.any():
            return p0, 0.0
        d = self.values(t[np.argmax(moved)])[:, 0] - p0
        return p0, float(np.arctan2(d[1], d[0]))


def schoenberg(f, t_first: float, spacing: float, count: int) -> tuple[np.ndarray, np.ndarray]:  # f(g) -> (n, 2)
    """Knots and coefficients of sum_j f(g_j) B_j(t): the uniform cubic B-spline whose control points are f at
    the knots' centres g_j = t_first + j spacing (Schoenberg's variation-diminishing approximation).

    Its k-th derivative is a convex combination of k-th divided differences of f, so |p'| and |p''|
    never exceed sup |f'| and sup |f''| (on vectors too): the speed profile's bounds survive the smoothing."""
    g = t_first + spacing * np.arange(count)
    knots = t_first - 2 * spacing + spacing * np.arange(count + DEGREE + 1)
    return knots, np.asarray(f(g), dtype=float)


def interpolate(t: np.ndarray, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Knots and coefficients of the natural cubic spline through (t_i, xy_i): of every C2 interpolant
    the one with the least integral of |p''|^2 (Holladay), so the least acceleration added."""
    s = make_interp_spline(t, xy, k=DEGREE, bc_type="natural")
    return s.t, s.c
