"""Replay: the firmware's own estimator over a recorded sensor log (`wmr-codegen replay`).

log.py (the CSV format and SensorLog), ros.py (MCAP and rosbag2 logs, the `ros` extra),
grid.py (the log on the control grid), engines.py (the exported C in float32 or double, or
the CasADi step), consistency.py (RMS, NEES, NIS), verdict.py (its status, by simulate's estimator bound),
run.py (all of it), outputs.py (the files).
"""
