"""ROS 2 logs: an MCAP file or a rosbag2 directory (MCAP or SQLite), read with `rosbags`.

Needs the `ros` extra (`pip install ".[ros]"`): rosbags reads both storages and decodes the
messages from its own ROS 2 type store, without a ROS installation. Topics, mapped by option:

  encoders  sensor_msgs/msg/JointState: the wheel joints' position (rad); the joints are
            named by --wheel-joints, else the one name with "right" and the one with "left"
  gyro      sensor_msgs/msg/Imu: angular_velocity.z (rad/s)
  fix       nav_msgs/msg/Odometry, geometry_msgs/msg/PoseWithCovarianceStamped or PoseStamped:
            the pose's x, y and yaw
  truth     (optional) any of the fix's types
  torque    (optional) sensor_msgs/msg/JointState: the wheel joints' effort (N m)

Times: the encoders', the gyro's and the truth's from their header stamps (when the reading was
taken); a fix describes its header stamp and arrived at its log time (when the recorder got it),
so its delay is the difference. All times are in seconds from the log's first log time, taken
in integer nanoseconds first so that no precision is lost to the epoch.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from wmr_codegen.errors import InputError
from wmr_codegen.replay.log import MAX_ROWS, SensorLog, Stream, above_limit, limit_reason

# Each role's values, as the CSV columns whose magnitude limits they share (replay.log.LIMITS).
COLUMNS = {"encoders": ("enc_R", "enc_L"), "gyro": ("gyro",), "torque": ("tau_R", "tau_L"), "fix": ("fix_x", "fix_y", "fix_theta"),
           "truth": ("true_x", "true_y", "true_theta")}


def _check_limits(f: str, topic: str, role: str, vals: np.ndarray) -> None:
    """A value above its quantity's magnitude limit is one line naming the topic and the message."""
    for j, name in enumerate(COLUMNS[role]):
        huge = above_limit(name, vals[:, j])
        if huge.any():
            i = int(np.argmax(huge))
            raise InputError(f, topic, f"message {i + 1}: {limit_reason(name, repr(float(vals[i, j])))}")

TOPICS = {"encoders": "/joint_states", "gyro": "/imu", "fix": "/fix", "truth": None, "torque": None}
POSE_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovarianceStamped", "geometry_msgs/msg/PoseStamped")
TYPES = {"encoders": ("sensor_msgs/msg/JointState",), "gyro": ("sensor_msgs/msg/Imu",), "fix": POSE_TYPES, "truth": POSE_TYPES,
         "torque": ("sensor_msgs/msg/JointState",)}


def is_ros_log(path: Path) -> bool:
    return path.suffix in (".mcap", ".db3") or (path.is_dir() and (path / "metadata.yaml").is_file())


def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _pose(msg) -> tuple[float, float, float]:
    pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
    q = pose.orientation
    yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
    return float(pose.position.x), float(pose.position.y), yaw


def _wheels(names: list[str], wanted: tuple[str, str] | None, f: str, topic: str) -> tuple[int, int]:
    if wanted is not None:
        missing = [w for w in wanted if w not in names]
        if missing:
            raise InputError(f, topic, f"no joint {missing[0]!r} in the JointState (its joints: {', '.join(names)})")
        return names.index(wanted[0]), names.index(wanted[1])
    pick = []
    for side in ("right", "left"):
        hits = [i for i, n in enumerate(names) if side in n.lower()]
        if len(hits) != 1:
            raise InputError(f, topic, f"cannot tell the {side} wheel among the joints {', '.join(names) or '(none)'}: "
                             "name them with --wheel-joints RIGHT,LEFT")
        pick.append(hits[0])
    return pick[0], pick[1]


def read_ros(path: str | Path, topics: dict[str, str | None] | None = None, wheel_joints: tuple[str, str] | None = None) -> SensorLog:
    """A SensorLog from a ROS 2 log (see the module); topics maps encoders, gyro, fix, truth, torque."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise InputError(str(path), None, "reading a ROS 2 log needs rosbags: pip install 'wmr-codegen[ros]'") from None
    path = Path(path)
    f = str(path)
    want = {**TOPICS, **(topics or {})}
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises its own errors for a bad file
        raise InputError(f, None, f"not a readable ROS 2 log ({type(exc).__name__}: {str(exc)[:160]})") from None
    try:
        by_topic = {c.topic: c for c in reader.connections}
        conns = {}
        for role, topic in want.items():
            if topic is None:
                continue
            c = by_topic.get(topic)
            if c is None:
                if role in ("truth", "torque"):
                    raise InputError(f, topic, f"no topic {topic!r} for the {role} (topics: {', '.join(sorted(by_topic))})")
                raise InputError(f, topic, f"no topic {topic!r} for the {role} (topics: {', '.join(sorted(by_topic)) or 'none'}); "
                                 f"map it with --{role}-topic")
            if c.msgtype not in TYPES[role]:
                raise InputError(f, topic, f"is {c.msgtype}, not {' or '.join(TYPES[role])} ({role})")
            conns[role] = c
        t_ref = reader.start_time
        data: dict[str, list] = {role: [] for role in conns}
        role_of = {c.id: role for role, c in conns.items()}
        count, joints, effort_joints = 0, None, None
        for c, t_log, raw in reader.messages(connections=list(conns.values())):
            count += 1
            if count > MAX_ROWS:
                raise InputError(f, c.topic, f"more than {MAX_ROWS} messages, the limit for a log read whole (split it)")
            role = role_of[c.id]
            msg = reader.deserialize(raw, c.msgtype)
            if role == "encoders":
                joints = joints or _wheels(list(msg.name), wheel_joints, f, c.topic)
                data[role].append((_stamp(msg), msg.position[joints[0]], msg.position[joints[1]]))
            elif role == "torque":
                effort_joints = effort_joints or _wheels(list(msg.name), wheel_joints, f, c.topic)
                data[role].append((_stamp(msg), msg.effort[effort_joints[0]], msg.effort[effort_joints[1]]))
            elif role == "gyro":
                data[role].append((_stamp(msg), msg.angular_velocity.z))
            else:
                data[role].append((_stamp(msg), t_log, *_pose(msg)))
    finally:
        reader.close()

    def seconds(ns: np.ndarray) -> np.ndarray:
        return (ns - t_ref) * 1e-9

    def stream(role: str) -> Stream:
        rows = data[role]
        if not rows:
            raise InputError(f, conns[role].topic, f"no messages for the {role}")
        stamp = np.array([r[0] for r in rows], dtype=np.int64)
        vals = np.array([r[1:] for r in rows], dtype=float)
        order = np.argsort(stamp, kind="stable")
        if np.isfinite(vals).all():
            _check_limits(f, conns[role].topic, role, vals)  # in the order of the messages
        stamp, vals = stamp[order], vals[order]
        bad = ~np.isfinite(vals).all(axis=1)
        if bad.any():
            raise InputError(f, conns[role].topic, f"message {int(order[np.argmax(bad)]) + 1}: a value is not finite")
        same = np.diff(stamp) <= 0
        if same.any():
            raise InputError(f, conns[role].topic, f"two messages stamped {int(stamp[np.argmax(same)])} ns: a stream's stamps must "
                             "increase strictly")
        return Stream(seconds(stamp), vals)

    enc, gyro = stream("encoders"), stream("gyro")
    fx = np.array(data["fix"], dtype=float).reshape(-1, 5) if data["fix"] else np.zeros((0, 5))
    stamps = np.array([r[0] for r in data["fix"]], dtype=np.int64)
    logs = np.array([r[1] for r in data["fix"]], dtype=np.int64)
    order = np.argsort(logs, kind="stable")
    fix_time, arrival = seconds(stamps[order]), seconds(logs[order])
    vals = fx[order, 2:5] if fx.size else np.zeros((0, 3))
    if fx.size and not np.isfinite(vals).all():
        raise InputError(f, conns["fix"].topic, "a fix is not finite")
    _check_limits(f, conns["fix"].topic, "fix", vals)
    late = fix_time > arrival
    if late.any():
        raise InputError(f, conns["fix"].topic, f"a fix stamped {int(stamps[order][np.argmax(late)])} ns arrived before it (log time "
                         f"{int(logs[order][np.argmax(late)])} ns)")
    truth = None
    if "truth" in conns:
        tr = np.array(data["truth"], dtype=float).reshape(-1, 5)
        ts = np.array([r[0] for r in data["truth"]], dtype=np.int64)
        o = np.argsort(ts, kind="stable")
        if not np.isfinite(tr[:, 2:5]).all():
            raise InputError(f, conns["truth"].topic, "a truth pose is not finite")
        _check_limits(f, conns["truth"].topic, "truth", tr[o, 2:5])
        truth = Stream(seconds(ts[o]), tr[o, 2:5])
    torque = stream("torque") if "torque" in conns else None
    facts = {"format": "ros2", "topics": {role: c.topic for role, c in conns.items()}, "start_time_ns": int(t_ref),
             "wheel_joints": list(wheel_joints) if wheel_joints else "by name"}
    return SensorLog(enc, gyro, Stream(arrival, vals), fix_time, torque, truth, f, facts)
