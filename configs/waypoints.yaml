# Way-point tracking without current (Fig. 9-14): U_d = 0.5 m/s, Vc = 0.
extends: waypoints_current.yaml
name: waypoints
description: "Way-points, U_d 0.5 m/s, no current, paper noise"
environment:
  current: {speed: 0.0, direction: 0.0}
