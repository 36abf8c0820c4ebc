# Thruster faults on the way-point run: the left thruster weak, then lost, then stuck.
extends: ../waypoints_current.yaml
name: faults_thrusters
clock: {mode: lockstep, duration: 30}
nodes:
  thrusters:
    faults:
      - {type: wrong, target: left, start: 5, duration: 5, scale: 0.5}
      - {type: "off", target: left, start: 12, duration: 3}
      - {type: stuck, target: right, start: 17, duration: 3}
      - {type: garbage, target: both, start: 22, duration: 1}
