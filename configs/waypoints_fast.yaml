# Way-point tracking with current at the higher transit speed: U_d = 1.0 m/s, Vc = 0.2 m/s at pi/4.
extends: waypoints_current.yaml
name: waypoints_fast
description: "Way-points, U_d 1.0 m/s, Vc 0.2 m/s at pi/4, paper noise"
clock: {duration: 605}
nodes:
  supervisor: {U_d: 1.0, timeout: 600}
