"""Waypoints -> a plane curve whose curvature is continuous: straight segments joined by clothoid pairs.

Each corner of the polyline is replaced by a symmetric pair of clothoids (Euler spirals): the
curvature rises linearly from 0 to its peak and falls back to 0, so that it is continuous and
its rate along the path is bounded, which is what the reference's second derivative (and so the
controller's torque) needs (docs/DECISIONS.md, "Paths as data"). The pair is tangent to both
segments, at the same distance d before and after the waypoint, and its tightest radius is
`radius` where the segments leave room for it: a corner takes at most half of each segment, so
that neighbouring corners never overlap; where it would need more, it is made tighter.

The curve is parametrised by its arc length sigma; every quantity below is exact (Fresnel
integrals for the clothoids), not tabulated.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import fresnel

# A turn this sharp or sharper has its two tangents (nearly) parallel: no corner of finite
# size joins them. A path that doubles back needs a waypoint more (two corners of a U-turn).
MAX_TURN_DEG = 175.0


def _half_clothoid(u: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Position (2, n) and heading of the clothoid from the origin, heading 0, curvature rate*u (rate > 0)."""
    scale = np.sqrt(np.pi / rate)
    s, c = fresnel(u / scale)
    return np.array([scale * c, scale * s]), rate * u**2 / 2


@dataclass(frozen=True)
class Corner:
    """A symmetric clothoid pair of length w turning by theta (signed, left positive), unit-size facts."""

    theta: float

    @property
    def tangent_length(self) -> float:
        """d / w: how far before (and after) the waypoint the pair starts, per metre of its length."""
        a = abs(self.theta)
        end = self._position(np.array([1.0]), 1.0)[:, 0]
        return float(end[0] - end[1] * np.cos(a) / np.sin(a))

    def _position(self, u: np.ndarray, w: float) -> np.ndarray:
        """Position along the pair of length w for a left turn by |theta|, from the origin, heading 0."""
        a = abs(self.theta)
        rate = 4 * a / w**2  # curvature 0 -> 2 a / w over w / 2
        first = u <= w / 2
        out = np.empty((2, u.size))
        out[:, first] = _half_clothoid(u[first], rate)[0]
        mid, _ = _half_clothoid(np.array([w / 2]), rate)
        t_mid = np.array([np.cos(a / 2), np.sin(a / 2)])
        back = _half_clothoid(w - u[~first], rate)[0]  # the mirror image across the pair's axis
        out[:, ~first] = back - 2 * t_mid[:, None] * (t_mid @ (back - mid))
        return out


@dataclass(frozen=True)
class Piece:
    """A straight piece (theta = 0) or a clothoid pair, from `start` with heading `heading`, length `length`."""

    start: tuple[float, float]
    heading: float
    length: float
    theta: float = 0.0  # the pair's signed turn; 0 for a straight piece


class Curve:
    """The smoothed polyline, parametrised by arc length; closed curves repeat with period `lap`."""

    def __init__(self, pieces: list[Piece], closed: bool):
        self.pieces, self.closed = pieces, closed
        self.starts = np.cumsum([0.0] + [p.length for p in pieces[:-1]])
        self.lap = float(self.starts[-1] + pieces[-1].length)

    def evaluate(self, sigma: np.ndarray) -> dict[str, np.ndarray]:
        """Position p (2, n), unit tangent t, curvature kappa and its rate dkappa/dsigma at arc lengths sigma.

        An open curve is evaluated on [0, lap] (beyond it, continued straight); a closed one modulo its lap.
        """
        s = np.asarray(sigma, dtype=float).ravel()
        s = np.mod(s, self.lap) if self.closed else s
        idx = np.clip(np.searchsorted(self.starts, s, side="right") - 1, 0, len(self.pieces) - 1)
        p, t = np.empty((2, s.size)), np.empty((2, s.size))
        kappa, dkappa = np.zeros(s.size), np.zeros(s.size)
        for i in np.unique(idx):
            m = idx == i
            piece, u = self.pieces[i], s[m] - self.starts[i]
            c, sn = np.cos(piece.heading), np.sin(piece.heading)
            rot = np.array([[c, -sn], [sn, c]])
            if piece.theta == 0.0:
                local, head = np.vstack([u, np.zeros_like(u)]), np.zeros_like(u)
            else:
                w, a, sign = piece.length, abs(piece.theta), np.sign(piece.theta)
                local = Corner(piece.theta)._position(u, w)
                rate = 4 * a / w**2
                first = u <= w / 2
                head = np.where(first, rate * u**2 / 2, a - rate * (w - u) ** 2 / 2)
                kappa[m] = sign * rate * np.where(first, u, w - u)
                dkappa[m] = sign * rate * np.where(first, 1.0, -1.0)
                local[1] *= sign
                head = sign * head
            p[:, m] = np.asarray(piece.start, float)[:, None] + rot @ local
            t[:, m] = np.vstack([np.cos(piece.heading + head), np.sin(piece.heading + head)])
        return {"p": p, "t": t, "kappa": kappa, "dkappa": dkappa}


def turn_angles(points: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Segment lengths, headings and the signed turn at each corner (open: interior waypoints only)."""
    nxt = np.roll(points, -1, axis=0) if closed else points[1:]
    seg = nxt - (points if closed else points[:-1])
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    headings = np.arctan2(seg[:, 1], seg[:, 0])
    prev = np.roll(headings, 1) if closed else headings[:-1]
    turns = np.mod(headings[0 if closed else 1 :] - prev + np.pi, 2 * np.pi) - np.pi
    return lengths, headings, turns


def smooth_polyline(points: np.ndarray, closed: bool, radius: float) -> Curve:
    """The curve of the module docstring. points: (n, 2), no two consecutive ones equal, no turn of
    MAX_TURN_DEG or more (the loader checks both). A closed curve starts in the middle of the first segment."""
    lengths, headings, turns = turn_angles(points, closed)
    n_seg = lengths.size
    # corner k sits at the start of segment k (closed: every segment; open: segments 1 .. n-1)
    first_corner = 0 if closed else 1
    d = np.zeros(n_seg)  # tangent length of the corner at the start of segment k
    w = np.zeros(n_seg)
    for j, theta in enumerate(turns):
        k = j + first_corner
        if theta == 0.0:
            continue
        unit = Corner(float(theta)).tangent_length
        room = min(lengths[k - 1], lengths[k]) / 2
        w[k] = min(2 * abs(theta) * radius, room / unit)  # radius w / (2 |theta|) where there is room
        d[k] = w[k] * unit
    pieces: list[Piece] = []

    def add_segment(k: int, frm: float, to: float) -> None:
        """The straight part of segment k from frm to to (distances from its start waypoint)."""
        if to - frm > 1e-12:
            c, s = np.cos(headings[k]), np.sin(headings[k])
            start = points[k] + frm * np.array([c, s])
            pieces.append(Piece((float(start[0]), float(start[1])), float(headings[k]), float(to - frm)))

    def add_corner(k: int) -> None:
        """The corner at the start waypoint of segment k."""
        if w[k] == 0.0:
            return
        h = headings[k - 1]
        start = points[k] - d[k] * np.array([np.cos(h), np.sin(h)])
        pieces.append(Piece((float(start[0]), float(start[1])), float(h), float(w[k]), float(turns[k - first_corner])))

    if closed:
        half = lengths[0] / 2
        add_segment(0, half, lengths[0] - d[1 % n_seg])
        for k in range(1, n_seg):
            add_corner(k)
            add_segment(k, d[k], lengths[k] - d[(k + 1) % n_seg])
        add_corner(0)
        add_segment(0, d[0], half)
    else:
        add_segment(0, 0.0, lengths[0] - (d[1] if n_seg > 1 else 0.0))
        for k in range(1, n_seg):
            add_corner(k)
            add_segment(k, d[k], lengths[k] - (d[k + 1] if k + 1 < n_seg else 0.0))
    return Curve(pieces, closed)
