# A handful of short positioning runs (the tests use it): two current speeds, two directions.
name: smoke
description: "Dynamic positioning for 20 s: Vc 0 and 0.3 m/s, from the east and the north"
base: positioning_current
duration: 20
time_limit: 120
axes:
  environment.current.speed: [0.0, 0.3]
  environment.current.direction: [0.0, 1.5707963267948966]
seeds: [1]
check:
  extends: default
  supervisor:
    failsafe_events: 0
    final_distance: {max: 30.0}
figures: &figures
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
  worst: 3
