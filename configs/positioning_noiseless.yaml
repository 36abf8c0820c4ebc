# The noiseless twin of positioning.yaml: same run, exact sensors.
extends: positioning.yaml
name: positioning_noiseless
description: "positioning, no sensor noise"
nodes:
  sensors:
    position: {noise: {}}
    heading: {noise: {}}
    velocity: {noise: {}}
    gyro: {noise: {}}
