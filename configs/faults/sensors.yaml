# Every fault type on the sensors of the way-point run, one after another (nodes/faults.py).
# Times are run time [s]; a fault without duration lasts to the end of the run. Quote "off":
# YAML reads a bare off as the boolean false.
extends: ../waypoints_current.yaml
name: faults_sensors
clock: {mode: lockstep, duration: 30}
nodes:
  sensors:
    position:
      faults:
        - {type: stuck, start: 4, duration: 2}
        - {type: slow, start: 8, duration: 2, divisor: 5}
        - {type: delayed, start: 12, duration: 2, latency: 0.5, jitter: 0.2}
        - {type: "off", start: 16, duration: 2}
    heading:
      faults:
        - {type: garbage, start: 4, duration: 1, garbage: bytes}
        - {type: garbage, start: 6, duration: 1, garbage: types}
        - {type: wrong, start: 10, duration: 2, offset: 0.3}
    velocity:
      faults:
        - {type: wrong, start: 4, duration: 2, scale: 2.0}
    gyro:
      faults:
        - {type: intermittent, start: 4, duration: 4, p: 0.5}
