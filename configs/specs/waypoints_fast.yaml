# Way-point tracking, U_d 1.0 m/s, Vc 0.2 m/s at pi/4 (Fig. 9-14, third run).
extends: waypoints_current.yaml
