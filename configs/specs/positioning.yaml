# Dynamic positioning, Vc = 0 (Fig. 4-8): converge to the target and stay there.
extends: default.yaml
supervisor:
  mission_state: complete
  final_distance: {max: 1.0}
  mean_distance_last100: {max: 1.0}
  failsafe_events: 0
