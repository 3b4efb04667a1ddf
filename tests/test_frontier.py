"""The frontiers of issue 14 (wmr_codegen.sim.frontier): the judging, the configurations it
writes, and the noise frontier's two ends."""
from __future__ import annotations

import pytest

from wmr_codegen.controller.config import default_config_path, load_config
from wmr_codegen.sim import frontier


def _fig(e=(0.01, 0.01), peak=1.0, tv=0.01, saturated=0.0):
    return {"max_abs_e": list(e), "peak_tau": peak, "tau_variation": tv, "saturated": saturated}


def test_a_point_meets_the_lab_row_only_with_every_figure_inside_it():
    b = frontier.LAB_BOUNDS
    assert frontier.meets(_fig(), b)
    assert not frontier.meets(_fig(e=(0.01, 0.014)), b)  # e_2 over 13 mm
    assert not frontier.meets(_fig(e=(0.026, 0.01)), b)
    assert not frontier.meets(_fig(peak=5.1), b)
    assert not frontier.meets(_fig(tv=0.051), b)
    assert not frontier.meets(_fig(saturated=0.001), b)
    assert not frontier.meets(_fig(e=(None, None)), b)  # a run that stopped


def test_a_design_point_changes_only_the_knobs_it_names(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(frontier._with(default_config_path().read_text(), {"sample_gain": 0.05, "torque_filter": 0.0}))
    cfg, base = load_config(path), load_config(None)
    assert (cfg.sample_gain, cfg.torque_filter) == (0.05, 0.0)
    assert cfg.replace(sample_gain=base.sample_gain, torque_filter=base.torque_filter) == base


@pytest.mark.slow
def test_the_default_meets_the_lab_row_at_the_lab_noise_and_not_at_a_centimetre(monkeypatch):
    monkeypatch.setattr(frontier, "POSITION_SIGMAS", (2e-4, 1e-2))
    monkeypatch.setattr(frontier, "LAWS", frontier.LAWS[:1])
    rows = frontier.noise_frontier(lambda _msg: None)
    assert [r["meets_lab_row"] for r in rows] == [True, False]
    assert rows[1]["tau_variation"] > 2 * rows[0]["tau_variation"]
