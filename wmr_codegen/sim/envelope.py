"""Plots that never alias: every sample, or a min/max envelope per pixel column.

Keeping every 10th sample of a period-2 signal draws a flat line; the envelope
of each column of pixels draws the band the signal really sweeps.
"""
from __future__ import annotations

import numpy as np

# About one bin per pixel column of a 7-inch figure at 110 dpi.
DEFAULT_COLUMNS = 800


def envelope(t: np.ndarray, y: np.ndarray, columns: int = DEFAULT_COLUMNS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_bin, y_min, y_max) over `columns` equal runs of samples; every sample if there are few."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    n = t.size
    if n <= 2 * columns:
        return t, y, y
    edges = np.linspace(0, n, columns + 1).astype(int)
    lo = np.minimum.reduceat(y, edges[:-1])
    hi = np.maximum.reduceat(y, edges[:-1])
    return t[edges[:-1]], lo, hi


def plot_signal(ax, t: np.ndarray, y: np.ndarray, label: str | None = None, columns: int = DEFAULT_COLUMNS, **kw):
    """Draw y(t) on ax: a line through every sample, or a filled min/max band with its mid line."""
    tb, lo, hi = envelope(t, y, columns)
    if tb.size == np.asarray(t).size:
        return ax.plot(tb, lo, label=label, lw=kw.pop("lw", 0.9), **kw)
    (line,) = ax.plot(tb, 0.5 * (lo + hi), lw=0.6, label=label, **kw)
    ax.fill_between(tb, lo, hi, color=line.get_color(), alpha=0.35, lw=0, step="post")
    return [line]
