# The noiseless twin of positioning.yaml: same run, exact sensors.
extends: positioning.yaml
name: positioning_noiseless
description: "positioning, no sensor noise"
nodes:
  sensors:
    position: {noise: {uniform: 0.0}}
    heading: {noise: {uniform: 0.0}}
    velocity: {noise: {uniform: 0.0}}
    gyro: {noise: {uniform: 0.0}}
