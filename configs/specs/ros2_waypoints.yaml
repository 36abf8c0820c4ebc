# Way-points with current driven from ROS 2 (configs/ros2_waypoints.yaml): every ball in order
# and the last point reached, held to the run-wide bounds. The example controller's law is
# simpler than the paper's, so no bound on the final heading or the current's estimate; the
# watchdog's time counts the discovery before the first command (1-3.5 s) and the end.
extends: waypoints.yaml
topics:
  # forwarded once per command from ROS 2, at the ROS 2 controller's rate, not the bridge's
  thrusters/cmd: {rate_ratio: null, longest_gap_periods: null}
  # published at status_rate and on every change of the watchdog, which the discovery trips
  bridge/status: {rate_ratio: null}
supervisor:
  watchdog_time_s: {max: 10.0}
