# Dynamic positioning without current (Fig. 4-8): from (-25, 0, 0) to the origin, Vc = 0.
# Paper gains (k1 = 0.04, k2 = 0.8, k3 = 2e3, k4 = 500, gamma = 15, kx1 = kx2 = ky1 = ky2 = 1),
# Theta^ 50 % off, 5 % uniform noise.
extends: waypoints_current.yaml
name: positioning
description: "Dynamic positioning, Vc = 0, paper noise"
clock: {duration: 405}
vehicle:
  initial: {x: -25, y: 0, psi: 0, u_r: 0, v_r: 0, r: 0}
environment:
  current: {speed: 0.0, direction: 0.0}
nodes:
  navigation:
    observer: {kx1: 1.0, kx2: 1.0, ky1: 1.0, ky2: 1.0}
  controller:
    gains: {k1: 0.04, k2: 0.8, k3: 2000, k4: 500, gamma: 15}
  supervisor:
    waypoints: [[0, 0]]
    epsilon: []
    arrive_radius: 1.0
    timeout: 400
