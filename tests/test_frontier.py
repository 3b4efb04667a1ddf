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


def test_simulate_takes_a_controller_config_as_it_takes_its_file(tmp_path):
    """The design frontier's points are ControllerConfig.replace of the default: the same run as the file."""
    import wmr_codegen

    cfg = load_config(None)
    by_config = wmr_codegen.simulate("example1", config=cfg, duration=2.0).summary
    by_file = wmr_codegen.simulate("example1", config=default_config_path(), duration=2.0).summary
    for key in ("steady_state_max_abs_e", "steady_state_peak_abs_tau", "tau_variation"):
        assert by_config[key] == by_file[key]
    other = wmr_codegen.simulate("example1", config=cfg.replace(torque_filter=0.0), duration=2.0).summary
    assert other["tau_variation"] != by_file["tau_variation"]


@pytest.mark.slow
def test_the_default_meets_the_lab_row_at_the_lab_noise_and_not_at_a_centimetre(monkeypatch):
    monkeypatch.setattr(frontier, "POSITION_SIGMAS", (2e-4, 1e-2))
    monkeypatch.setattr(frontier, "LAWS", frontier.LAWS[:1])
    rows = frontier.noise_frontier(lambda _msg: None)
    assert [r["meets_lab_row"] for r in rows] == [True, False]
    assert rows[1]["tau_variation"] > 2 * rows[0]["tau_variation"]
