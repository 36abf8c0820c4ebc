# The noiseless twin of waypoints_fast.yaml: same run, exact sensors.
extends: waypoints_fast.yaml
name: waypoints_fast_noiseless
description: "waypoints_fast, no sensor noise"
nodes:
  sensors:
    position: {noise: {uniform: 0.0}}
    heading: {noise: {uniform: 0.0}}
    velocity: {noise: {uniform: 0.0}}
    gyro: {noise: {uniform: 0.0}}
