"""The full-rate torque metrics catch chattering that a clip bound and a decimated plot hide."""
from __future__ import annotations

import numpy as np

from wmr_codegen.sim.envelope import envelope
from wmr_codegen.sim.metrics import torque_metrics

RATE, T_MAX = 1000.0, 30.0


def _run(tau_cmd: np.ndarray, gamma: np.ndarray | None = None):
    t = np.arange(tau_cmd.shape[1]) / RATE
    applied = np.clip(tau_cmd, -T_MAX, T_MAX)
    g = np.full(t.size, 2.0) if gamma is None else gamma
    return torque_metrics(t, tau_cmd, applied, g, g, T_MAX, steady_state_from=t[-1] / 2)


def test_a_sample_rate_square_wave_is_caught_although_its_peak_meets_the_limit():
    n = 4000
    k = np.arange(n)
    cmd = np.vstack([np.where(k % 2 == 0, 149.0, -30.0)] * 2)  # what the tuned configuration commanded
    m = _run(cmd)
    assert max(m["steady_state_peak_abs_tau"]) <= T_MAX  # the bound a clip satisfies...
    assert m["tau_variation"] == [60.0, 60.0]  # ... and what a motor feels
    assert m["steady_state_saturated_fraction"] == 1.0 and m["clipped_fraction"] == 1.0
    assert min(m["clipped_sign_changes_per_s"]) >= 999.0
    assert min(m["steady_state_sign_changes_per_s"]) >= 999.0


def test_a_smooth_torque_has_tiny_variation_and_no_clipped_chatter():
    t = np.arange(4000) / RATE
    cmd = np.vstack([0.8 * np.sin(t), 0.5 * np.cos(0.75 * t)])
    m = _run(cmd)
    assert max(m["tau_variation"]) < 1e-3
    assert m["steady_state_saturated_fraction"] == 0.0 and m["clipped_fraction"] == 0.0
    assert m["clipped_sign_changes_per_s"] == [0.0, 0.0]
    assert max(m["steady_state_peak_abs_tau"]) <= 0.8


def test_clipping_while_closing_a_gap_is_not_chattering():
    t = np.arange(4000) / RATE
    cmd = np.vstack([np.where(t < 0.5, 80.0, 0.3 * np.sin(t))] * 2)
    m = _run(cmd)
    assert 0.1 < m["clipped_fraction"] < 0.2
    assert max(m["clipped_sign_changes_per_s"]) <= 0.25  # at most the one change as the clip ends


def test_gain_drift_is_the_relative_growth_over_the_steady_state_window():
    t = np.arange(4000) / RATE
    gamma = 2.0 + t  # grows by 2 over the second half, from 4
    m = _run(np.zeros((2, t.size)), gamma)
    np.testing.assert_allclose(m["gain_drift"], (gamma[-1] - gamma[2000]) / gamma[2000])


def test_the_envelope_of_a_period_2_signal_spans_both_levels_where_decimation_draws_a_line():
    y = np.where(np.arange(40000) % 2 == 0, 30.0, -30.0)
    t = np.arange(y.size) / RATE
    assert np.ptp(y[::10]) == 0.0  # every 10th sample: a flat line
    _, lo, hi = envelope(t, y, 800)
    assert np.all(lo == -30.0) and np.all(hi == 30.0)
    tb, lo, hi = envelope(t[:1000], y[:1000], 800)  # few samples: all of them
    assert tb.size == 1000 and np.array_equal(lo, hi)
