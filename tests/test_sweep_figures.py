"""Sweep figures that read at any run count: bins of several runs each, controllers that do not hide
each other, the infeasible share on an axis of its own, an error CDF that starts at 0."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from wmr_codegen.sim.sweep import report  # noqa: E402
from wmr_codegen.sim.sweep.spec import load_spec  # noqa: E402


@pytest.fixture
def kept(monkeypatch):
    """The figures the report draws, kept open instead of closed."""
    figs = []
    monkeypatch.setattr(plt, "close", lambda fig=None: figs.append(fig))
    return figs


def _rows(spec, runs: int, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    frames = []
    for c in spec.controllers:  # the same design for every controller, equal success: the worst case for overlap
        d = {col: rng.uniform(0.7, 1.3, runs) for col in spec.swept()}
        d.update(controller=c.name, success=np.arange(runs) % 2 == 0, feasible=np.arange(runs) % 4 != 0, finished=True,
                 steady_state_max_abs_e_1=np.linspace(0.001, 0.05, runs), steady_state_max_abs_e_2=np.linspace(0.001, 0.02, runs))
        frames.append(pd.DataFrame(d))
    return pd.concat(frames, ignore_index=True)


@pytest.mark.parametrize("runs, bins", [(16, 4), (8, 2), (1000, 8)])
def test_the_title_states_the_bins_each_panel_draws(tmp_path, kept, runs, bins):
    spec = load_spec("robustness")
    assert report.plot_success_vs_factors(_rows(spec, runs), spec, tmp_path / "s.png")
    fig = kept[-1]
    assert f"({bins} bins of about {runs // bins} runs a controller" in fig._suptitle.get_text()
    lines = [ln for ln in fig.axes[0].get_lines() if ln.get_label() in {c.name for c in spec.controllers}]
    assert len(lines) == len(spec.controllers) and all(len(ln.get_xdata()) == bins for ln in lines)


def test_controllers_with_equal_rates_are_drawn_apart(tmp_path, kept):
    spec = load_spec("robustness")
    report.plot_success_vs_factors(_rows(spec, 16), spec, tmp_path / "s.png")
    xs = [tuple(ln.get_xdata()) for ln in kept[-1].axes[0].get_lines()]
    assert len(set(xs)) == len(xs), "two controllers' markers at the same places"


def test_the_infeasible_share_has_an_axis_of_its_own(tmp_path, kept):
    spec = load_spec("robustness")
    report.plot_success_vs_factors(_rows(spec, 16), spec, tmp_path / "s.png")
    fig = kept[-1]
    success_ax = fig.axes[0]
    bars = [ax for ax in fig.axes if ax.patches and ax is not success_ax and ax.bbox.bounds == success_ax.bbox.bounds]
    assert bars and not success_ax.patches[1:], "the bars must not share the success-rate axis"
    assert "infeasible" in bars[0].get_ylabel() and bars[0].get_ylim() == (0.0, 1.0)


def test_the_error_cdf_starts_at_zero_with_few_runs(tmp_path, kept):
    spec = load_spec("robustness")
    report.plot_cdf(_rows(spec, 4), spec, tmp_path / "c.png")
    ax = kept[-1].axes[0]
    assert ax.get_ylim()[0] == 0.0
    assert all(ln.get_ydata()[0] == 0.0 for ln in ax.get_lines() if "runs" in ln.get_label())
