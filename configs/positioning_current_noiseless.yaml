# The noiseless twin of positioning_current.yaml: same run, exact sensors.
extends: positioning_current.yaml
name: positioning_current_noiseless
description: "positioning_current, no sensor noise"
nodes:
  sensors:
    position: {noise: {}}
    heading: {noise: {}}
    velocity: {noise: {}}
    gyro: {noise: {}}
