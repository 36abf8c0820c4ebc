# Way-point tracking, U_d 0.5 m/s, Vc 0.2 m/s at pi/4 (Fig. 9-14): the balls in order, the
# last point reached facing the current, and the current estimated.
extends: waypoints.yaml
supervisor:
  heading_error_deg: {abs_max: 15.0}
  V_c_hat_error_pct: {abs_max: 5.0}
  saturation_time_s: {max: 60.0}
