"""`replay`: a run's sensor log reproduces its estimate; logs from CSV and MCAP agree; irregular logs.

The round trip: `simulate` on lab sensors writes sensor_log.csv (the raw frames the firmware saw)
and the estimate into timeseries.csv; `replay` of that log with the CasADi step (emitted as the
compiled loop emits it) gives the run's estimate bit for bit, the exported double C within
rounding and the exported float32 C within the bounds stated here.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

import wmr_codegen
from wmr_codegen.replay.grid import on_grid
from wmr_codegen.replay.log import SensorLog, Stream, csv_text, from_frames, read_csv
from wmr_codegen.replay.run import replay
from wmr_codegen.sensors.suite import load_suite
from wmr_codegen.sim.results import write_run

# float32 C against the double estimate on the same frames, 1 s of lab sensors (measured:
# 3.6e-7 m, 3.9e-7 rad, 8.1e-5 rad/s; DECISIONS "Replay").
FLOAT_POSITION, FLOAT_HEADING, FLOAT_WHEEL = 1e-5, 1e-5, 1e-2


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float).view(np.uint64)


@pytest.fixture(scope="module")
def lab_run(tmp_path_factory):
    run = wmr_codegen.simulate("example1", sensors="lab", duration=1.0, tau_max=30, seed=3)
    res = run.result
    res.meta.update({"fix_latency_samples": 7, "fix_heading": 1})  # as simulate's command line records them
    out = tmp_path_factory.mktemp("lab")
    write_run(res, run.scenario, out, "lab", run.loop.criteria(run.inputs), plots=False)
    return run, out


def test_simulate_writes_the_sensor_log_and_the_exact_estimate(lab_run):
    run, out = lab_run
    res = run.result
    ts = pd.read_csv(out / "timeseries.csv")
    meas = ts[["meas_x_M", "meas_y_M", "meas_theta", "meas_phidot_R", "meas_phidot_L"]].to_numpy().T
    assert np.array_equal(bits(meas), bits(res.meas))
    log = read_csv(out / "sensor_log.csv")
    assert np.array_equal(bits(log.encoders.values.T), bits(res.frames[0:2]))
    assert np.array_equal(bits(log.gyro.values[:, 0]), bits(res.frames[2]))
    valid = res.frames[6] == 1
    assert log.fixes.n == int(valid.sum()) > 0
    assert np.array_equal(bits(log.fixes.values.T), bits(res.frames[3:6, valid]))
    assert np.allclose(log.fixes.t - log.fix_time, 0.007, atol=1e-12)  # each fix 7 samples late, as the suite's latency
    assert np.array_equal(log.truth.values.T, res.x[:3])


def test_round_trip_bit_for_bit_in_double_and_within_the_bound_in_float32(lab_run):
    run, out = lab_run
    res = run.result
    log = read_csv(out / "sensor_log.csv")
    suite = load_suite("lab")
    casadi = replay(log, suite, engine="casadi")
    assert casadi.result.engine == "casadi"
    assert np.array_equal(bits(casadi.result.meas), bits(res.meas)), "the CasADi step on the log is the run's estimate"
    double = replay(log, suite, engine="double")
    assert np.abs(double.result.meas - res.meas).max() <= 1e-12
    f32 = replay(log, suite, engine="float")
    d = np.abs(f32.result.meas - res.meas)
    assert d[:2].max() <= FLOAT_POSITION and d[2].max() <= FLOAT_HEADING and d[3:].max() <= FLOAT_WHEEL
    assert d[:2].max() > 0  # float32 is not double
    for rp in (casadi, double, f32):
        s = rp.summary
        assert s["samples_replayed"] == res.t.size and s["fixes_fused"] == int((res.frames[6] == 1).sum())
        assert s["fixes_rejected"] == 0 and s["resets"] == 0
        # The NIS is consistent; the pose's NEES lies in its 95 % band in 76 % of this 1 s run's
        # samples (81 % over 10 s, as with the 6-state filter): the truth's slips (31) are not the
        # filter's random walks, and the first second is the slip rate's start-up.
        assert s["rms_position_error"] < 2e-3 and 0.7 < s["nees_inside_95"] <= 1.0 and s["nis_inside_95"] > 0.8
        assert s["status"] == "ok" and s["rms_position_error"] <= s["estimator_bound"]


def test_a_ros2_mcap_log_and_the_same_log_as_csv_replay_to_equal_results(lab_run, tmp_path):
    rosbags = pytest.importorskip("rosbags")  # noqa: F841 (the ros extra)
    from wmr_codegen.replay.ros import read_ros

    run, out = lab_run
    log = read_csv(out / "sensor_log.csv")
    bag = tmp_path / "bag"
    write_mcap(log, bag, t0_ns=1_700_000_000_123_456_789)
    mcap = next(bag.glob("*.mcap"))
    topics = {"encoders": "/joint_states", "gyro": "/imu", "fix": "/mocap", "truth": "/truth"}
    from_mcap = read_ros(mcap, topics)
    from_dir = read_ros(bag, topics)  # the rosbag2 directory, metadata.yaml and all
    assert np.array_equal(from_mcap.encoders.values, from_dir.encoders.values)
    # What the bag holds is the log: angles and rates exactly, times to the nanosecond.
    assert np.array_equal(from_mcap.encoders.values, log.encoders.values)
    assert np.abs(from_mcap.fix_time - log.fix_time).max() < 2e-9
    assert np.abs(from_mcap.fixes.values[:, :2] - log.fixes.values[:, :2]).max() == 0
    csv = tmp_path / "converted.csv"
    csv.write_text(csv_text(from_mcap))
    from_csv = read_csv(csv)
    suite = load_suite("lab")
    a = replay(from_mcap, suite, engine="float", rate=1000.0)
    b = replay(from_csv, suite, engine="float", rate=1000.0)
    for name in ("meas", "xi", "P_diag", "report"):
        assert np.array_equal(bits(getattr(a.result, name)), bits(getattr(b.result, name))), name
    assert a.summary["fixes_fused"] == b.summary["fixes_fused"] == log.fixes.n
    # and close to the run's own estimate (the stamps are whole nanoseconds)
    assert np.abs(a.result.meas[:2] - run.result.meas[:2]).max() < 1e-4


def test_a_ros2_value_above_its_magnitude_limit_names_the_topic_and_the_message(tmp_path):
    pytest.importorskip("rosbags")
    from wmr_codegen.errors import InputError
    from wmr_codegen.replay.ros import read_ros

    log = circle_log(np.random.default_rng(3), duration=0.2)
    gyro = log.gyro.values.copy()
    gyro[4, 0] = 1e308
    bag = tmp_path / "bag"
    write_mcap(SensorLog(log.encoders, Stream(log.gyro.t, gyro), log.fixes, log.fix_time, None, log.truth, "x"), bag, 10**18)
    with pytest.raises(InputError, match=r"key '/imu': message 5: 1e\+308 is above 1000 rad/s in magnitude"):
        read_ros(bag, {"encoders": "/joint_states", "gyro": "/imu", "fix": "/mocap", "truth": "/truth"})


def write_mcap(log: SensorLog, path, t0_ns: int) -> None:
    """The log as a ROS 2 bag in MCAP storage: JointState, Imu, PoseWithCovarianceStamped fixes
    stamped with the time they describe and logged at their arrival, PoseStamped truth."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Quat, Point, Vec = T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Vector3"]
    Pose, PoseCov = T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/PoseWithCovariance"]

    def ns(t: float) -> int:
        return t0_ns + int(round(t * 1e9))

    def header(t: float):
        n = ns(t)
        return Header(stamp=Time(sec=n // 1_000_000_000, nanosec=n % 1_000_000_000), frame_id="odom")

    def pose(x, y, th):
        return Pose(position=Point(x=float(x), y=float(y), z=0.0), orientation=Quat(x=0.0, y=0.0, z=math.sin(th / 2), w=math.cos(th / 2)))

    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cj = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        ci = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts)
        cf = w.add_connection("/mocap", "geometry_msgs/msg/PoseWithCovarianceStamped", typestore=ts)
        ct = w.add_connection("/truth", "geometry_msgs/msg/PoseStamped", typestore=ts)
        zeros9 = np.zeros(9)
        msgs = []
        for t, (r, l) in zip(log.encoders.t, log.encoders.values):
            m = T["sensor_msgs/msg/JointState"](header=header(t), name=["wheel_left_joint", "wheel_right_joint"],
                                                position=np.array([l, r]), velocity=np.zeros(2), effort=np.zeros(2))
            msgs.append((ns(t), cj, "sensor_msgs/msg/JointState", m))
        for t, (g,) in zip(log.gyro.t, log.gyro.values):
            m = T["sensor_msgs/msg/Imu"](header=header(t), orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0), orientation_covariance=zeros9,
                                         angular_velocity=Vec(x=0.0, y=0.0, z=float(g)), angular_velocity_covariance=zeros9,
                                         linear_acceleration=Vec(x=0.0, y=0.0, z=0.0), linear_acceleration_covariance=zeros9)
            msgs.append((ns(t), ci, "sensor_msgs/msg/Imu", m))
        for arrival, tau, v in zip(log.fixes.t, log.fix_time, log.fixes.values):
            m = T["geometry_msgs/msg/PoseWithCovarianceStamped"](header=header(tau), pose=PoseCov(pose=pose(*v), covariance=np.zeros(36)))
            msgs.append((ns(arrival), cf, "geometry_msgs/msg/PoseWithCovarianceStamped", m))
        for t, v in zip(log.truth.t, log.truth.values):
            msgs.append((ns(t), ct, "geometry_msgs/msg/PoseStamped", T["geometry_msgs/msg/PoseStamped"](header=header(t), pose=pose(*v))))
        for t, c, typ, m in sorted(msgs, key=lambda e: e[0]):
            w.write(c, t, ts.serialize_cdr(m, typ))


def circle_log(rng, enc_rate=250.0, gyro_rate=400.0, fix_rate=50.0, delays=(0.005, 0.015), duration=3.0, gap=(1.2, 1.5)):
    """A robot on a circle (0.5 m/s, 0.4 rad/s, no slip), sensors at their own rates with jitter,
    an encoder gap, fixes late by a delay drawn from `delays`; the truth at 1 kHz."""
    model = wmr_codegen.Model.load()
    r, b = model.params["r"], model.params["b"]
    v, w = 0.5, 0.4

    def truth(t):
        th = w * t
        return np.column_stack([v / w * np.sin(th), v / w * (1 - np.cos(th)), th])

    def jittered(rate):
        t = np.arange(0, duration, 1 / rate)
        return np.sort(t + rng.uniform(0, 0.2 / rate, t.size))

    te = jittered(enc_rate)
    te = te[(te < gap[0]) | (te > gap[1])]
    wheels = np.column_stack([(v + w * b) / r * te, (v - w * b) / r * te])
    step = 2 * np.pi / 4096
    enc = step * np.floor(wheels / step)
    tg = jittered(gyro_rate)
    gyro = w + 8.7e-3 + 2.4e-4 * np.sqrt(gyro_rate) * rng.standard_normal(tg.size)
    tau = np.arange(0.02, duration, 1 / fix_rate)
    arrival = tau + rng.uniform(*delays, tau.size)
    keep = arrival < duration
    tau, arrival = tau[keep], arrival[keep]
    fixes = truth(tau) + rng.standard_normal((tau.size, 3)) * [2e-4, 2e-4, 2e-3]
    tt = np.arange(0, duration, 1e-3)
    return SensorLog(Stream(te, enc), Stream(tg, gyro[:, None]), Stream(arrival, fixes), tau, None, Stream(tt, truth(tt)), "circle",
                     {"format": "test"})


def test_an_irregular_log_replays_on_the_control_grid_and_fixes_at_their_own_time_beat_their_arrival():
    rng = np.random.default_rng(7)
    log = circle_log(rng)
    suite = load_suite("lab")  # 7 ms of compiled latency; the log's delays are 5 to 15 ms
    g = on_grid(log, 1000.0, 7)
    assert g.t.size == int(np.floor((min(log.encoders.t[-1], log.gyro.t[-1]) - g.t[0]) * 1000 + 1e-9)) + 1
    assert g.facts["longest_gap_encoders_s"] > 0.29
    assert g.facts["fixes_placed"] + g.facts["fixes_outside_grid"] + g.facts["fixes_sharing_a_sample"] == log.fixes.n
    assert g.facts["fixes_fused_before_arrival"] > 0  # delays above 7.5 ms
    measured = replay(log, suite, engine="double", rate=1000.0)
    arrival = replay(log, suite, engine="double", rate=1000.0, timing="arrival")
    m, a = measured.summary, arrival.summary
    assert m["status"] == "ok" and m["fixes_rejected"] == 0
    assert m["rms_position_error"] < 1e-3, m["rms_position_error"]
    # A fix fused as the pose of 7 ms ago when it was 5-15 ms old errs by v (d - 7 ms): up to 4 mm at 0.5 m/s.
    assert a["rms_position_error"] > 1.5 * m["rms_position_error"]
    # the median delay as the firmware's latency
    med = replay(log, suite, engine="double", rate=1000.0, latency="median", timing="arrival")
    assert med.summary["latency_samples"] == 10
    assert med.summary["rms_position_error"] < a["rms_position_error"]


def test_read_csv_reads_what_csv_text_wrote(tmp_path):
    rng = np.random.default_rng(1)
    frames = np.vstack([rng.standard_normal((6, 50)), (np.arange(50) % 5 == 0).astype(float)])
    log = from_frames(np.arange(50) * 1e-3, frames, 7, True, rng.standard_normal((3, 50)), rng.standard_normal((2, 50)))
    p = tmp_path / "log.csv"
    p.write_text(csv_text(log))
    back = read_csv(p)
    for name in ("encoders", "gyro", "fixes", "torque", "truth"):
        a, b = getattr(log, name), getattr(back, name)
        assert np.array_equal(bits(a.t), bits(b.t)) and np.array_equal(bits(a.values), bits(b.values)), name
    assert np.array_equal(bits(log.fix_time), bits(back.fix_time))


def test_the_log_of_a_run_with_the_c_controller_in_the_loop_replays_to_its_estimate_bit_for_bit():
    """SIL (--controller-impl c-float): the firmware runs inline in the stages' library, emitted as the
    compiled loop's, so its log replays to its estimate exactly too."""
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.core import build_controller
    from wmr_codegen.sim.scenario import load_scenario
    from wmr_codegen.sim.sil import simulate_c

    model = wmr_codegen.Model.load()
    sc = load_scenario("example1").replace(duration=0.5, steady_state_from=0.25, tau_max=30.0)
    res = simulate_c(model, build_controller(model, load_config(None)), sc, "c-float", sensors=load_suite("lab"), seed=4,
                     compare=False)
    assert res.frames is not None and res.frames.shape == (7, 500)
    log = from_frames(res.t, res.frames, 7, True, res.x[:3], res.tau)
    rp = replay(log, load_suite("lab"), engine="casadi")
    assert np.array_equal(bits(rp.result.meas), bits(res.meas))
