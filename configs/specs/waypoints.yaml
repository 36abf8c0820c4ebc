# Way-point tracking, U_d 0.5 m/s, Vc = 0 (Fig. 9-14): every ball visited in order, then
# convergence to the last point.
extends: default.yaml
supervisor:
  mission_state: complete
  balls_in_order: true
  final_distance: {max: 5.0}
  failsafe_events: 0
