# How much model error does the adaptation absorb? The paper's way-point run with current
# (U_d 0.5 m/s, Vc 0.2 m/s at pi/4, paper noise) with the initial Theta^ from -50 % to +100 %
# off the true model, with the adaptation (28) on (the paper's Gamma) and off (Gamma = 0).
name: mismatch
description: "Way-points with current: initial Theta^ error -50 % to +100 %, adaptation on/off"
base: waypoints_current
time_limit: 900
axes:
  nodes.controller.mismatch: {from: -0.5, to: 1.0, step: 0.25}
  nodes.controller.gains.Gamma:
    - [10000, 10000, 10000, 1000, 1000, 2000, 2000, 2000, 1000, 100, 100]
    - [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
seeds: [1, 2]
check: waypoints_current
figures:
  final_distance: supervisor.final_distance
  mean_distance_last100: supervisor.mean_distance_last100
  balls_reached: supervisor.balls_reached
  heading_error_deg: supervisor.heading_error_deg
  u_r_final: supervisor.u_r_final
  V_c: supervisor.V_c
  V_c_hat_error_pct: supervisor.V_c_hat_error_pct
  saturation_time_s: supervisor.saturation_time_s
  failsafe_events: supervisor.failsafe_events
  mission_state: supervisor.mission_state
report:
  heatmap: [nodes.controller.mismatch, nodes.controller.gains.Gamma]
  distribution: final_distance
  worst: 6
