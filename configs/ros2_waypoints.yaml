# Way-points with current (Fig. 9-14: U_d 0.5 m/s, Vc 0.2 m/s at pi/4) driven from ROS 2: the
# ros2 bridge takes the controller's place (the node keeps the name "controller", so the
# thrusters' watchdog and the supervisor watch it as they watch the paper's controller), and a
# ROS 2 node (examples/ros2_controller/) closes the loop over DDS:
#   hil up ros2_waypoints --clock realtime          # terminal 1 (or --clock warp=N)
#   python examples/ros2_controller/controller.py   # terminal 2
# DDS runs on wall time: realtime or warp=N only (lockstep and hil sim are refused at load).
extends: waypoints_current.yaml
name: ros2_waypoints
description: "Way-points with current, a ROS 2 controller through the ros2 bridge"
clock: {mode: realtime}
nodes:
  controller:
    type: ros2
    rate: 50
    stale: 0.12
  # a command stays fresh three ROS 2 controller periods (25 Hz), whatever the bridge's rate:
  # thrust is zero 0.12 s after the last command from ROS 2
  thrusters: {watchdog: 0.12}
  # the mission's failsafe after 1 s without a command (50 periods of the bridge): a command
  # crosses DDS twice and two more processes, and a stall of a loaded host of a few tenths of
  # a second should cost the mission no failsafe; the watchdog above still zeroes thrust
  supervisor: {stale_periods: 50}
