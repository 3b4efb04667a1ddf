"""Paths as data: waypoints and timed poses as targets, smoothed and timed for the robot, and the
closed loop taking the reference as a stream, so that a new path needs no recompile and a Scenario
subclass cannot get another scenario's loop from the cache."""
from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

import wmr_codegen
from _badinput import cli, one_error_line
from wmr_codegen import Model
from wmr_codegen.cbuild import find_compiler
from wmr_codegen.controller.config import load_config
from wmr_codegen.errors import InputError
from wmr_codegen.sim.loop import library
from wmr_codegen.sim.scenario import Scenario, Signal, load_scenario

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler")

SLIPS = """
[slip.gamma_R]
sin = 0.25
omega = 1.0
[slip.eta]
offset = 0.125
"""


def _path_scenario(tmp_path, csv: str, duration: float = 3.0, extra: str = "speed = 0.5\nradius = 0.5\n") -> str:
    (tmp_path / "path.csv").write_text(csv)
    f = tmp_path / "path.toml"
    f.write_text(f"duration = {duration}\nsteady_state_from = {duration / 2}\n[target]\nfile = \"path.csv\"\n{extra}{SLIPS}"
                 "[plant]\ntau_max = 30.0\n")
    return str(f)


@pytest.fixture()
def builds(tmp_path, monkeypatch):
    """A fresh cache, and the number of closed-loop libraries compiled into it."""
    monkeypatch.setenv("WMR_CODEGEN_CACHE", str(tmp_path / "cache"))
    count = [0]
    build = library.build

    def counting(*args, **kwargs):
        count[0] += 1
        return build(*args, **kwargs)

    monkeypatch.setattr(library, "build", counting)
    return count


@needs_cc
def test_a_path_file_changed_by_one_waypoint_gives_another_run_with_no_recompile(tmp_path, builds):
    f = _path_scenario(tmp_path, "x,y\n0,0\n1.5,0\n1.5,1.0\n", duration=5.0)
    first = wmr_codegen.simulate(f)
    assert builds[0] == 1
    lib = first.loop.library
    (tmp_path / "path.csv").write_text("x,y\n0,0\n1.5,0\n1.5,-1.0\n")  # the last waypoint moved
    second = wmr_codegen.simulate(f)
    assert builds[0] == 1, "the new path compiled a new loop"
    assert second.loop.library == lib
    # The same loop, another target: the second reference turns right where the first turned left,
    # and the runs part from there, bit for bit the same before.
    ref1, ref2 = first.loop.reference, second.loop.reference
    assert ref1[-1, 1] > 0.05 and ref2[-1, 1] < -0.05
    apart = np.flatnonzero(np.any(ref1 != ref2, axis=1))[0]
    assert 0 < apart and np.array_equal(first.result.x[:, :apart + 1], second.result.x[:, :apart + 1])
    assert np.abs(first.result.x - second.result.x).max() > 0.01


class Circle(Scenario):
    """The old workaround: a subclass that writes its own target, a circle of 1 m at 0.5 m/s."""

    def ref(self, t):
        w = 0.5
        return ca.vertcat(ca.cos(w * t), ca.sin(w * t), -w * ca.sin(w * t), w * ca.cos(w * t))

    def ref_acc(self, t):
        w = 0.5
        return ca.vertcat(-(w**2) * ca.cos(w * t), -(w**2) * ca.sin(w * t))


@needs_cc
def test_a_scenario_subclass_with_the_figure_eights_coefficients_and_another_path_gets_its_own_run(builds):
    """The cache key hashed the harmonic coefficients, so the subclass got the figure-eight's loop back."""
    base = load_scenario("example1")
    eight = base.replace(target=(Signal(sin=2.0, omega=0.2), Signal(sin=1.0, omega=0.4)), duration=2.0, steady_state_from=1.0,
                         initial_pose=(-0.35, -0.35, 0.785))
    circle = Circle(**{fl.name: getattr(eight, fl.name) for fl in dataclasses.fields(Scenario)})
    ran_eight = wmr_codegen.simulate(eight, tau_max=30.0)
    ran_circle = wmr_codegen.simulate(circle, tau_max=30.0)
    reference = wmr_codegen.simulate(circle, tau_max=30.0, backend="sx")  # the circle in CasADi's VM, no cache
    assert np.abs(ran_circle.result.x - reference.result.x).max() < 1e-8
    assert np.abs(ran_circle.result.x - ran_eight.result.x).max() > 0.1


def _timed(name: str, duration: float = 40.0, tau_max: float = 30.0):
    from wmr_codegen.sim.scenario import time_scenario

    model = Model.load()
    sc = load_scenario(name).replace(duration=duration, tau_max=tau_max)
    return time_scenario(sc, model, load_config()), model


@pytest.mark.parametrize("name", ["rounded_square", "aisle_uturn"])
def test_the_timed_path_is_continuous_to_its_second_derivative(name):
    """p, p' and p'' have no jump at any knot (the controller differences p' and needs p''); p''' is bounded."""
    sc, _ = _timed(name)
    tp = sc.target
    inner = tp.knots[(tp.knots > 0) & (tp.knots < tp.horizon)]
    for order in (0, 1, 2):
        left, right = tp.values(inner - 1e-9, order), tp.values(inner + 1e-9, order)
        assert np.abs(left - right).max() < 1e-7, order
    t = np.arange(0.0, tp.horizon, 1e-3)
    jerk = np.diff(tp.values(t, 2), axis=1) / 1e-3
    assert np.isfinite(jerk).all() and np.hypot(*jerk).max() < 10.0


def test_the_corners_curvature_is_continuous_and_tangent_to_the_segments():
    from wmr_codegen.sim.paths.geometry import smooth_polyline

    pts = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
    curve = smooth_polyline(pts, closed=True, radius=0.75)
    s = np.linspace(0.0, curve.lap, 400_001)
    g = curve.evaluate(s)
    step = s[1] - s[0]
    assert np.abs(np.diff(g["kappa"])).max() < 1.01 * step * np.abs(g["dkappa"]).max()  # no jump: the rate bounds it
    assert np.abs(np.diff(g["p"], axis=1) / step - g["t"][:, :-1]).max() < 1e-3  # t is the tangent, |p'| = 1
    assert np.isclose(1 / np.abs(g["kappa"]).max(), 0.75, rtol=1e-3)
    on_sides = np.minimum.reduce([np.abs(g["p"][1]), np.abs(g["p"][1] - 4), np.abs(g["p"][0]), np.abs(g["p"][0] - 4)])
    assert np.max(on_sides[np.abs(g["kappa"]) == 0]) < 1e-12  # the straight parts lie on the square's sides


@pytest.mark.parametrize("case", ["table1", "slow wheels", "weak motors"])
def test_the_speed_profile_keeps_to_the_cruise_speed_and_the_ratings(case):
    from wmr_codegen.sim.paths.profile import path_limits, robot_ratings
    from wmr_codegen.sim.paths.target import time_waypoints

    model, cfg = Model.load(), load_config()
    tau_max = 2.0 if case == "weak motors" else 30.0
    if case == "slow wheels":
        cfg = cfg.replace(v_max=2.0)  # 0.8 x 0.15 m x 2 rad/s = 0.24 m/s at the rim
    sc = load_scenario("rounded_square")
    limits = path_limits(robot_ratings(model.params, cfg, tau_max), model.params, model.M(), sc.target.speed)
    tp = time_waypoints(sc.target, limits, 40.0)
    t = np.arange(0.0, 40.0, 1e-3)
    v, a = np.hypot(*tp.values(t, 1)), np.hypot(*tp.values(t, 2))
    assert v.max() <= min(limits.speed, limits.wheel_speed) * (1 + 1e-9)
    assert a.max() <= limits.a_max * (1 + 1e-9)
    assert v[0] == 0.0 and a[0] == 0.0  # from rest
    if case != "weak motors":  # whose acceleration of 0.04 m/s^2 never reaches the cruise speed on a side
        assert v.max() > 0.9 * min(limits.speed, limits.wheel_speed)  # and not needlessly slow


def test_an_open_path_starts_on_its_first_waypoint_and_stops_on_its_last():
    sc, model = _timed("aisle_uturn", duration=45.0)
    tp = sc.target
    assert np.allclose(tp.values(0.0)[:, 0], [0.0, 0.0]) and np.allclose(tp.values(44.0)[:, 0], [0.0, 3.0], atol=1e-12)
    assert np.hypot(*tp.values(44.0, 1)[:, 0]) == 0.0
    c = model.params["c"]
    assert np.allclose(sc.initial_pose, (-c, 0.0, 0.0))  # P on the path's start, heading along it


def test_timed_poses_are_followed_as_given(tmp_path):
    from wmr_codegen.sim.scenario import time_scenario

    t = np.linspace(0.0, 4.0, 9)
    rows = "\n".join(f"{a!r},{math.cos(a)!r},{math.sin(a)!r}" for a in t.tolist())
    f = _path_scenario(tmp_path, "t,x,y\n" + rows + "\n", duration=4.0, extra="")
    sc = time_scenario(load_scenario(f), Model.load(), load_config())
    assert np.abs(sc.target.values(t) - np.array([np.cos(t), np.sin(t)])).max() < 1e-12
    with pytest.raises(InputError, match="end at t = 4 s, before the run does"):
        time_scenario(load_scenario(f).replace(duration=5.0), Model.load(), load_config())


def test_the_feasibility_check_judges_a_path():
    """Perfect tracking of the rounded square under the packaged slips needs 5.6 rad/s of a wheel and
    1.5 N m; under (31) at full size (slip scale 4 of the packaged quarter) 14 rad/s and 9 N m, more than
    the lab row's 5 N m; with wheels bounded at 5 rad/s no controller can follow it."""
    from wmr_codegen.sim.feasibility import assess

    sc, model = _timed("rounded_square")
    v_max = load_config().v_max
    runs = lambda n: ([model.params] * n, [sc.initial_pose[2]] * n, [30.0] * n, [(0.0, 0.0)] * n, [{}] * n)  # noqa: E731
    p, th, tau, dist, um = runs(2)
    quarter, full = assess(sc, model, p, [1.0, 4.0], th, tau, dist, um, v_max)
    assert quarter.feasible and 5.0 < quarter.wheel_speed < 6.5 and quarter.torque_share * 30.0 < 2.0
    assert full.feasible and full.wheel_speed > 13.0 and full.torque_share * 30.0 > 5.0
    p, th, tau, dist, um = runs(1)
    (slow,) = assess(sc, model, p, [1.0], th, tau, dist, um, 5.0)
    assert not slow.feasible and "rad/s" in slow.reason


def test_the_target_is_not_part_of_the_loops_cache_key_and_the_slips_are():
    from wmr_codegen.sim.loop.executors import key_inputs
    from wmr_codegen.sim.loop.library import key_of

    model, cfg = Model.load(), load_config()
    ex1 = load_scenario("example1")
    key = lambda sc: key_of(key_inputs(model, cfg, sc, 1000.0, 1, 4, "native", "cc"))  # noqa: E731
    assert key(ex1) == key(load_scenario("example2").replace(initial_pose=ex1.initial_pose))  # another target, the same slips
    assert key(ex1) != key(ex1.replace(slip=(ex1.slip[0], ex1.slip[1], Signal(offset=0.25))))


BAD = {
    "one waypoint": ("x,y\n1,2\n", None, "needs at least 2 waypoints"),
    "a duplicate point": ("x,y\n0,0\n1,0\n1,0\n2,1\n", "line 4", "the same point as the one before it"),
    "NaN": ("x,y\n0,0\n1,nan\n2,1\n", "line 3", "column y: not finite"),
    "not a number": ("x,y\n0,0\n1,abc\n", "line 3", "column y: not a number"),
    "non-monotonic time": ("t,x,y\n0,0,0\n1,1,0\n0.5,2,0\n3,3,0\n", "line 4", "is not after the pose before it"),
    "a time not from 0": ("t,x,y\n1,0,0\n2,1,0\n", "line 2", "the first pose must be at t = 0"),
    "a U-turn on one waypoint": ("x,y\n0,0\n2,0\n0,0.01\n", "line 3", "turns back"),
    "no header": ("0,0\n1,0\n", "line 1", "the header must be"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_path_file_gets_one_line_naming_the_file_the_row_and_the_reason(tmp_path, case):
    text, key, reason = BAD[case]
    extra = "" if text.startswith("t,") else "speed = 0.5\n"
    f = _path_scenario(tmp_path, text, extra=extra)
    code, _, err = cli("simulate", "--scenario", f, "--out", str(tmp_path / "out"))
    line = one_error_line(err)
    assert code == 2 and str(tmp_path / "path.csv") in line and reason in line, line
    assert key is None or f"key '{key}'" in line, line
    assert not (tmp_path / "out").exists()


def test_a_huge_path_file_is_refused_before_it_is_read(tmp_path):
    from wmr_codegen.sim.paths.files import MAX_PATH_BYTES

    f = _path_scenario(tmp_path, "x,y\n")
    with open(tmp_path / "path.csv", "r+b") as h:
        h.truncate(MAX_PATH_BYTES + 1)
    code, _, err = cli("simulate", "--scenario", f, "--out", str(tmp_path / "out"))
    line = one_error_line(err)
    assert code == 2 and "path.csv" in line and f"larger than the limit of {MAX_PATH_BYTES} bytes" in line, line


@pytest.mark.parametrize("body, key, reason", [
    ("waypoints = [[0, 0], [1, 0], [1, 0]]\nspeed = 0.5\n", "target.waypoints[2]", "the same point"),
    ("waypoints = [[0, 0], [1, nan]]\nspeed = 0.5\n", "target.waypoints[1]", "not finite"),
    ("waypoints = [[0, 0], [1, 0]]\n", "target.speed", "missing"),
    ("waypoints = [[0, 0], [1, 0], [1, 1]]\nclosed = true\nspeed = 0.5\nradius = -1.0\n", "target.radius", "must be positive"),
    ("waypoints = [[0, 0]]\nspeed = 0.5\nfile = \"p.csv\"\n", "target", "either waypoints or file"),
])
def test_bad_waypoints_in_the_toml_name_the_key(tmp_path, body, key, reason):
    f = tmp_path / "s.toml"
    f.write_text(f"duration = 2.0\n[target]\n{body}{SLIPS}")
    code, _, err = cli("simulate", "--scenario", str(f), "--out", str(tmp_path / "out"))
    line = one_error_line(err)
    assert code == 2 and str(f) in line and f"key '{key}'" in line and reason in line, line


def test_a_waypoint_path_without_a_torque_limit_is_refused(tmp_path):
    """The path is timed by the acceleration the limit allows: the scenario's, the run's, or else the
    robot's rated torque_limit; with none of them (here --tau-max 0) there is nothing to time it by."""
    f = tmp_path / "s.toml"
    f.write_text(f"duration = 2.0\n[target]\nwaypoints = [[0, 0], [1, 0]]\nspeed = 0.5\n{SLIPS}")
    code, _, err = cli("simulate", "--scenario", str(f), "--tau-max", "0", "--out", str(tmp_path / "out"))
    line = one_error_line(err)
    assert code == 2 and "key 'plant.tau_max'" in line and "--tau-max" in line, line


def test_the_continuous_mode_follows_a_path_through_casadis_bspline():
    """ref(t) and ref_acc(t) as MX expressions (casadi.bspline) equal the numpy spline the loop's stream
    comes from, and cvodes integrates the closed loop on them."""
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.sim.runner import simulate_continuous

    sc, model = _timed("rounded_square", duration=1.0)
    t = ca.MX.sym("t")
    f = ca.Function("f", [t], [sc.ref(t), sc.ref_acc(t)])
    ts = np.linspace(0.0, 1.0, 201)
    ref, acc = (np.array(v) for v in f.map(ts.size)(ca.DM(ts).T))
    assert np.abs(ref - sc.reference_stream(200.0, 201).T).max() < 1e-12
    assert np.abs(acc - sc.target.values(ts, 2)).max() < 1e-12
    res = simulate_continuous(model, build_controller(model, load_config()), sc)
    assert res.status == "finished" and res.t[-1] == pytest.approx(1.0) and np.abs(res.diag[:2]).max() < 0.05
