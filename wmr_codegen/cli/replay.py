"""`wmr-codegen replay`: the firmware's own estimator over a recorded log; estimate.csv, innovations.csv, figures."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from wmr_codegen.cli.common import exit_status, floats, name_arg, path_arg
from wmr_codegen.errors import InputError

IMPLS = {"c-float": "float", "c": "double", "casadi": "casadi"}
FORMAT_HELP = """\
the CSV log: a header row NAME[UNIT], then one row per arrival time; every row has t and any
of the groups below, a group's cells all given or all empty (that sensor had nothing then):
  t                                  s | ms | us | ns   when the row's readings arrived
  enc_R, enc_L                       rad | deg | counts  wheel angles (counts: --sensors' counts_per_rev)
  gyro                               rad/s | deg/s      yaw rate
  fix_time, fix_x, fix_y[, fix_theta] s..; m | mm; rad | deg   a pose fix and the time it describes
  tau_R, tau_L          (optional)   N m                commanded torques
  true_x, true_y, true_theta (opt.)  m | mm; rad | deg  ground truth: RMS errors, NEES
rows in order of t, each stream's times strictly increasing, no two fixes describing one time; enc,
gyro and fix columns required; a cell's magnitude at most 1e10 s, 1e10 rad (wheel angles), 1e3 rad/s,
1e7 m, 1e6 rad (headings), 1e6 N m.
a ROS 2 log (.mcap, .db3 or a rosbag2 directory, pip install ".[ros]"): sensor_msgs/JointState
(wheel positions), sensor_msgs/Imu (angular_velocity.z), nav_msgs/Odometry or
geometry_msgs/PoseWithCovarianceStamped / PoseStamped (fixes, stamped with the time they describe).

status (summary.json) and exit status:
  0  ok: the estimate's RMS position error against the log's truth is within the estimator bound
     (simulate's: 3 x (fix noise + the truth's speed x (latency + one fix gap)), at least 1 mm)
  1  stopped: the firmware refused a sample; or the machinery failed
  2  bad input (a bad log, option or suite), one line on stderr; nothing written
  3  the replay ran and is not ok, one line on stderr: estimator_diverged (above the bound, or the
     estimate went non-finite), fixes_not_fused (under a tenth of the fixes on the grid fused: dead
     reckoning) or no_truth (no truth columns: the error cannot be judged)"""


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "replay",
        help="run the firmware's own estimator over a recorded sensor log",
        description=(
            "Run the estimator firmware (the exported float32 C by default, the code of the MCU) over a recorded "
            "log: the encoders, the gyro and the pose fixes on the control grid, each fix placed where its delay is "
            "the firmware's latency. Writes estimate.csv (pose, slips, gyro bias, the covariance's diagonal), "
            "innovations.csv (each fix's innovation, NIS and the gate's decision), log.csv (the log as read), "
            "summary.json (with ground truth: RMS errors, NEES and NIS against their chi-square bands) and figures."
        ),
        epilog=FORMAT_HELP + "\n\nexamples:\n"
               "  wmr-codegen simulate --sensors lab --out runs/lab && wmr-codegen replay --log runs/lab/sensor_log.csv --out runs/lab-replay\n"
               "  wmr-codegen replay --log robot.mcap --sensors my_suite.toml --fix-topic /mocap/pose --out runs/robot",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--log", type=path_arg, required=True, metavar="FILE", help="a CSV log (format below) or a ROS 2 log (.mcap, .db3, rosbag2 directory)")
    p.add_argument("--out", type=path_arg, required=True, metavar="DIR")
    p.add_argument("--sensors", default="lab", type=name_arg, metavar="lab|field|FILE",
                   help="the sensors the firmware is configured for (default lab): encoder counts, gyro density, fix "
                        "deviations, latency, whether fixes carry a heading")
    p.add_argument("--estimator", choices=("ekf", "cv"), default="ekf", help="the slip-aware EKF (default) or the generic one")
    p.add_argument("--impl", choices=tuple(IMPLS), default="c-float",
                   help="c-float (default: the exported float32 C), c (the exported double C) or casadi (the CasADi "
                        "step as the compiled loop runs it: a simulate run's log replays to its estimate bit for bit)")
    p.add_argument("--config", type=path_arg, metavar="FILE", help="controller TOML whose [estimator] table sets the estimator "
                   "(random walks, output gain, wheel observer, innovation_gate, reset_after); default the packaged one")
    p.add_argument("--model", type=path_arg, metavar="DIR", help="a directory 'generate' wrote (default: the packaged Table 1)")
    p.add_argument("--rate", type=float, metavar="HZ", help="the control rate (default: the encoders' median rate)")
    p.add_argument("--latency", metavar="S|median", help="the firmware's fix latency (default: the suite's; median: the log's "
                   "median fix delay)")
    p.add_argument("--fix-timing", choices=("measured", "arrival"), default="measured",
                   help="measured (default): each fix where its delay is the latency, fused at its own time; arrival: "
                        "when it arrived, as the robot's firmware got it")
    p.add_argument("--initial-pose", metavar="X,Y,THETA", help="the firmware's initial pose (default: the truth at the first "
                   "sample, else the first fix)")
    g = p.add_argument_group("ROS 2 logs")
    g.add_argument("--encoders-topic", default="/joint_states", metavar="TOPIC", help="sensor_msgs/JointState (default /joint_states)")
    g.add_argument("--gyro-topic", default="/imu", metavar="TOPIC", help="sensor_msgs/Imu (default /imu)")
    g.add_argument("--fix-topic", default="/fix", metavar="TOPIC", help="Odometry, PoseWithCovarianceStamped or PoseStamped (default /fix)")
    g.add_argument("--truth-topic", metavar="TOPIC", help="ground truth, of the fix's types (optional)")
    g.add_argument("--torque-topic", metavar="TOPIC", help="sensor_msgs/JointState whose effort is the commanded torque (optional)")
    g.add_argument("--wheel-joints", metavar="RIGHT,LEFT", help="the wheel joints' names (default: the names with 'right' and 'left')")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    return p


def _latency(text: str | None) -> float | str | None:
    if text is None or text == "median":
        return text
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value >= 0 or value == float("inf"):
        raise InputError("command line", "--latency", f"must be a non-negative number of seconds or 'median' (got {text!r})")
    return value


def run(args: argparse.Namespace) -> int:
    from wmr_codegen.fsutil import check_output_dir, write_directory_atomically
    from wmr_codegen.sim import limits

    rate = limits.finite_option(args.rate, "--rate", positive=True)
    latency = _latency(args.latency)
    pose = floats(args.initial_pose, 3, "--initial-pose")
    joints = None
    if args.wheel_joints is not None:
        joints = tuple(args.wheel_joints.split(","))
        if len(joints) != 2 or not all(joints):
            raise InputError("command line", "--wheel-joints", f"must be two joint names, RIGHT,LEFT (got {args.wheel_joints!r})")
    check_output_dir(args.out, "replay")

    from wmr_codegen.controller.config import load_config
    from wmr_codegen.replay import outputs
    from wmr_codegen.replay.log import csv_text, read_csv
    from wmr_codegen.replay.ros import is_ros_log, read_ros
    from wmr_codegen.replay.run import replay
    from wmr_codegen.sensors.suite import load_suite

    suite = load_suite(args.sensors)
    if suite.ideal:
        raise InputError("command line", "--sensors", "the ideal suite has no sensors to replay; give lab, field or a raw suite")
    settings = load_config(args.config).estimator_settings()
    log_path = Path(args.log)
    if is_ros_log(log_path):
        topics = {"encoders": args.encoders_topic, "gyro": args.gyro_topic, "fix": args.fix_topic, "truth": args.truth_topic,
                  "torque": args.torque_topic}
        log = read_ros(log_path, topics, joints)
    else:
        log = read_csv(log_path, suite.counts_per_rev)
    rp = replay(log, suite, kind=args.estimator, engine=IMPLS[args.impl], rate=rate, latency=latency, timing=args.fix_timing,
                settings=settings, model=args.model, pose0=pose)

    def fill(tmp: Path) -> None:
        summary = outputs.write(rp, tmp, plots=not args.no_plots)
        (tmp / "log.csv").write_text(csv_text(log))
        inputs = {"log": str(log_path), "sensors": str(args.sensors), "estimator": args.estimator, "impl": args.impl,
                  "config": str(args.config or "packaged controller_smooth.toml"), "model": None if args.model is None else str(args.model)}
        (tmp / "manifest.json").write_text(json.dumps({"generator": "wmr-codegen", "kind": "replay", "inputs": inputs}, indent=2) + "\n")
        shown = ("status", "message", "engine", "samples_replayed", "fixes_fused", "fixes_rejected", "resets", "nis_mean", "nis_mean_consistent",
                 "rms_position_error", "estimator_bound", "rms_heading_error", "nees_mean", "nees_inside_95")
        print(json.dumps({k: summary[k] for k in shown if summary.get(k) is not None}, indent=2))

    write_directory_atomically(args.out, fill, kind="replay")
    status = rp.summary["status"]
    if status != "ok":
        what = {"stopped": "stopped", "no_truth": "cannot be judged"}.get(status, "does not track")
        print(f"wmr-codegen: the replay of {log_path} {what} ({status}): {rp.summary['message']}", file=sys.stderr)
    return exit_status(status)
