# The noiseless twin of waypoints_current.yaml: same run, exact sensors.
extends: waypoints_current.yaml
name: waypoints_current_noiseless
description: "waypoints_current, no sensor noise"
nodes:
  sensors:
    position: {noise: {uniform: 0.0}}
    heading: {noise: {uniform: 0.0}}
    velocity: {noise: {uniform: 0.0}}
    gyro: {noise: {uniform: 0.0}}
