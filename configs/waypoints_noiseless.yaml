# The noiseless twin of waypoints.yaml: same run, exact sensors.
extends: waypoints.yaml
name: waypoints_noiseless
description: "waypoints, no sensor noise"
nodes:
  sensors:
    position: {noise: {}}
    heading: {noise: {}}
    velocity: {noise: {}}
    gyro: {noise: {}}
