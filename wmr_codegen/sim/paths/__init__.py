"""Paths as data: a scenario's target as waypoints or timed poses, smoothed and timed for the robot.

geometry (waypoints -> a curve of continuous curvature), profile (the speed profile the robot's
ratings allow), spline (the timed reference as a cubic B-spline of time), files (the CSV reader),
target (the target forms a scenario holds and the timing that turns waypoints into a reference).
docs/DECISIONS.md, "Paths as data", argues each choice.
"""
