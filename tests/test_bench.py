"""`bench` on a recorded closed loop: the replay harness times every step of a real trajectory."""
from __future__ import annotations

from wmr_codegen import Model
from wmr_codegen.bench import c_step_trajectory_ns, record_trajectory
from wmr_codegen.controller.config import load_config
from wmr_codegen.controller.core import build_controller
from wmr_codegen.sim.scenario import load_scenario


def test_replay_times_every_recorded_step_in_both_precisions(repo, tmp_path):
    model = Model.load()
    ctl = build_controller(model, load_config())
    scenario = load_scenario("example1").replace(duration=0.3, steady_state_from=0.1)
    record = tmp_path / "trajectory.bin"
    n = record_trajectory(model, ctl, scenario, record)
    assert n == 300 and record.stat().st_size == 300 * 10 * 8
    for precision in ("double", "float"):
        r = c_step_trajectory_ns(repo / "generated" / "c", tmp_path, record, precision, repeats=2)
        assert r["steps"] == n  # the harness exits 1 if any recorded step is refused
        assert 0 < r["median_ns"] <= r["p99_ns"] <= r["worst_ns"]
        assert r["worst_over_median"] >= 1.0
