# The noiseless twin of waypoints_current.yaml: same run, exact sensors.
extends: waypoints_current.yaml
name: waypoints_current_noiseless
description: "waypoints_current, no sensor noise"
nodes:
  sensors:
    position: {noise: {}}
    heading: {noise: {}}
    velocity: {noise: {}}
    gyro: {noise: {}}
