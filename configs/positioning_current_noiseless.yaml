# The noiseless twin of positioning_current.yaml: same run, exact sensors.
extends: positioning_current.yaml
name: positioning_current_noiseless
description: "positioning_current, no sensor noise"
nodes:
  sensors:
    position: {noise: {uniform: 0.0}}
    heading: {noise: {uniform: 0.0}}
    velocity: {noise: {uniform: 0.0}}
    gyro: {noise: {uniform: 0.0}}
