# Dynamic positioning, Vc = 0.5 m/s at pi/4 (Fig. 4-8): converge, face the current
# (psi -> phi_c + pi), hold station at u_r -> Vc, and estimate the current (V^c -> Vc).
extends: positioning.yaml
supervisor:
  heading_error_deg: {abs_max: 10.0}
  u_r_final: {min: 0.45, max: 0.55}
  V_c_hat_error_pct: {abs_max: 5.0}
