# The noiseless twin of waypoints.yaml: same run, exact sensors.
extends: waypoints.yaml
name: waypoints_noiseless
description: "waypoints, no sensor noise"
nodes:
  sensors:
    position: {noise: {uniform: 0.0}}
    heading: {noise: {uniform: 0.0}}
    velocity: {noise: {uniform: 0.0}}
    gyro: {noise: {uniform: 0.0}}
