# Where does dynamic positioning hold station? The paper's positioning run (start 25 m west of
# the target, paper gains, Theta^ 50 % off, 5 % uniform noise on every sensed signal) over the
# current speed 0 to 0.6 m/s and eight directions, three seeds each: 168 runs of 150 s.
# Condition (7) k1 > 2 Vc/gamma (k1 = 0.04, gamma = 15 m) holds only below Vc = 0.3 m/s: the
# config check warns for every run at or above it (the `warnings` column of results.csv).
name: current_envelope
description: "Dynamic positioning over the current speed and direction, paper noise, 3 seeds"
base: positioning_current
duration: 150
time_limit: 300
axes:
  environment.current.speed: {from: 0.0, to: 0.6, step: 0.1}
  environment.current.direction: {from: 0.0, to: 5.497787143782138, count: 8}
seeds: [1, 2, 3]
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
  worst: 8
