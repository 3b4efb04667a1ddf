"""No run ends `ok` outside its tracking bound: a grid of slips, wheel-speed bounds and torque limits on
the Table 1 robot and on a 25 kg robot regenerated from its own table, each run judged on the full
series (simulate) and in the loop (a sweep's figures), and the verdict checked against the figures."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

import wmr_codegen
from wmr_codegen.controller.config import data_path, load_config
from wmr_codegen.sim.feasibility import Feasibility

SLIPS = (0.0, 1.0, 1.8)
V_MAX = (15.0, 40.0)  # rad/s: the default's bound, and one that no longer holds the command
TAU_MAX = (0.0, 2.0, 30.0)  # N m: none, too little for the transient, the default's limit
DURATION = 10.0  # s: the default tracks Example 1 from t = 5 s on (steady state t >= 5 s)
# The 25 kg robot of the issue that found it ending `ok` with 1.4 m of error: Table 1 with these.
ROBOT_25KG = {"m_c": 21.0, "I_c": 1.2, "a": 0.05, "c": 0.3, "I_w": 0.0064, "I_D": 0.0032, "b": 0.225, "r": 0.08}


@pytest.fixture(scope="module")
def robot_25kg(tmp_path_factory):
    """`wmr-codegen generate --params my_robot.toml --out DIR` of the 25 kg robot."""
    import re

    from wmr_codegen.cli import main

    d = tmp_path_factory.mktemp("robot25")
    text = data_path("table1.toml").read_text()
    for key, value in ROBOT_25KG.items():
        text, n = re.subn(rf"^{key} = \S+", f"{key} = {value!r}", text, flags=re.M)
        assert n == 1, key
    (d / "robot.toml").write_text(text)
    assert main(["generate", "--params", str(d / "robot.toml"), "--out", str(d / "model"), "--quiet"]) == 0
    return d / "model"


def _check(summary: dict, in_loop: dict) -> None:
    """The verdict against the figures it rests on, the same in the loop as on the full series."""
    status, e, bound = summary["status"], summary["steady_state_max_abs_e"], summary["tracking_bound"]
    within = e is not None and e[0] <= bound[0] and e[1] <= bound[1]
    assert in_loop["status"] == status and in_loop["message"] == summary["message"], (in_loop["status"], status)
    if status == "ok":  # the property: ok means it tracks, and nothing else is ok
        assert summary["finished"] and within and summary["feasible"], summary
    if summary["finished"] and within and summary["feasible"]:
        assert status == "ok", summary["message"]  # and a run that tracks is not refused the word
    if status == "infeasible":
        assert not summary["feasible"]
    if status == "wheel_speed_bound":
        assert not within and summary["steady_state_vd_capped_fraction"] > 0
    if status == "torque_limit":
        assert not within and summary["steady_state_saturated_fraction"] > 0
    if status == "above_bound":
        assert not within and not summary["steady_state_vd_capped_fraction"] and not summary["steady_state_saturated_fraction"]


def _grid(model) -> list[str]:
    statuses = []
    for v_max, slip, tau_max in itertools.product(V_MAX, SLIPS, TAU_MAX):
        cfg = load_config().replace(v_max=v_max)
        run = wmr_codegen.simulate("example1", config=cfg, model=model, slip_scale=slip, tau_max=tau_max, duration=DURATION,
                                   allow_infeasible=True)
        s = run.summary
        # the in-loop figures of the same run (what a sweep row gets), judged by the same criteria
        feasibility = Feasibility(s["feasible"], s["feasible_wheel_speed"], v_max, s["feasible_torque_share"])
        in_loop = run.loop.run_metrics([run.inputs], criteria=[run.loop.criteria(run.inputs, feasibility)])[0]
        _check(s, in_loop)
        statuses.append(s["status"])
    return statuses


def test_no_run_of_table_1_ends_ok_outside_its_tracking_bound():
    statuses = _grid(None)
    # not a vacuous grid: runs that track, and runs that do not for each reason the grid reaches
    assert {"ok", "infeasible", "torque_limit"} <= set(statuses), statuses
    assert any(s in ("wheel_speed_bound", "above_bound") for s in statuses), statuses


def test_no_run_of_a_25_kg_robot_ends_ok_outside_its_tracking_bound(robot_25kg):
    """The issue's robot: with the default's v_max of 15 rad/s (1.2 m/s at its rim) it ended `ok`
    1.4 m off the target; now each of its runs is ok only within the bound, or says why not."""
    statuses = _grid(robot_25kg)
    assert "infeasible" in statuses and any(s != "ok" for s in statuses), statuses
    counts = {s: statuses.count(s) for s in set(statuses)}
    assert sum(counts.values()) == len(V_MAX) * len(SLIPS) * len(TAU_MAX), counts


def test_the_25_kg_robot_on_the_default_is_refused_before_it_runs(robot_25kg):
    """Without --allow-infeasible both examples are refused: the slips need more wheel speed than 15 rad/s."""
    from wmr_codegen.errors import InputError

    for example in ("example1", "example2"):
        with pytest.raises(InputError) as exc:
            wmr_codegen.simulate(example, model=robot_25kg, tau_max=30.0, duration=DURATION)
        assert "cannot be followed" in exc.value.reason and "wheel-speed bound 15 rad/s" in exc.value.reason
        assert np.isfinite(float(exc.value.reason.split(" rad/s of a wheel")[0].split()[-1]))
