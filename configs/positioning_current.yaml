# Dynamic positioning in a current (Fig. 4-8): Vc = 0.5 m/s at pi/4; the vehicle ends facing
# the current (psi -> phi_c + pi) with u_r -> Vc.
extends: positioning.yaml
name: positioning_current
description: "Dynamic positioning, Vc 0.5 m/s at pi/4, paper noise"
environment:
  current: {speed: 0.5, direction: 0.7853981633974483}
