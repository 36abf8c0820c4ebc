# Way-point tracking with current, Fig. 9-14 of the paper: U_d = 0.5 m/s, Vc = 0.2 m/s at pi/4.
# Paper gains (k2 = 1.8, k3 = 1e3, k4 = 500, kx1 = ky1 = 1, kx2 = ky2 = 0.25), Theta^ 50 % off,
# 5 % uniform noise on x, y, psi, u_r, v_r and r.
name: waypoints_current
description: "Way-points (Fig. 9-14), U_d 0.5 m/s, Vc 0.2 m/s at pi/4, paper noise"
seed: 1
clock: {mode: lockstep, duration: 905}
vehicle:
  id: sirene
  initial: {x: 0, y: 0, psi: 0, u_r: 0, v_r: 0, r: 0}
environment:
  current: {speed: 0.2, direction: 0.7853981633974483}
zenoh:
  listen: ["tcp/127.0.0.1:7447"]
# Where the nodes run under `hil up` (`--processes per-node`: one process each): the emulation,
# navigation with the current observer, the controller, and the mission supervisor.
processes:
  plant: [vehicle, thrusters, sensors]
  navigation: [navigation]
  controller: [controller]
  supervisor: [supervisor, visualizer]
nodes:
  vehicle: {rate: 50, substeps: 4}
  thrusters: {backend: emulated, rate: 50, time_constant: 0.2}
  sensors:
    rate: 50
    position: {rate: 10, noise: {uniform: 0.05}}
    heading: {rate: 25, noise: {uniform: 0.05}}
    velocity: {rate: 10, noise: {uniform: 0.05}}
    gyro: {rate: 50, noise: {uniform: 0.05}}
  navigation:
    rate: 50
    observer: {kx1: 1.0, kx2: 0.25, ky1: 1.0, ky2: 0.25}
  controller:
    rate: 25
    gains: {k1: 0.04, k2: 1.8, k3: 1000, k4: 500, gamma: 15}
    mismatch: 0.5
  supervisor:
    rate: 5
    waypoints: [[25, 0], [50, 0], [75, 0], [100, 0], [125, 0], [125, -25], [125, -50],
                [125, -75], [125, -100], [125, -125], [125, -125]]
    epsilon: [5, 5, 5, 5, 20, 5, 5, 5, 5, 5]
    U_d: 0.5
    arrive_radius: 5.0
    timeout: 900
  visualizer: {rate: 10, scene_rate: 1}
