# A dozen runs of the current envelope (current_envelope.yaml): the paper's positioning run for
# 150 s at Vc 0.1, 0.3 and 0.5 m/s from four directions, seed 1. What bench/campaign.py times
# `hil campaign` on against a shell loop and `xargs -P N` of `hil sim` + `hil check`.
name: current_slice
description: "Dynamic positioning for 150 s: Vc 0.1, 0.3, 0.5 m/s from four directions, seed 1"
base: positioning_current
duration: 150
time_limit: 300
axes:
  environment.current.speed: [0.1, 0.3, 0.5]
  environment.current.direction: {from: 0.0, to: 4.71238898038469, count: 4}
seeds: [1]
check:
  extends: default
  supervisor:
    final_distance: {max: 1.0}
    failsafe_events: 0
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
  heatmap: [environment.current.speed, environment.current.direction]
  distribution: final_distance
  worst: 4
