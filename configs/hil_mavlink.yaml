# The paper's way-point mission (Fig. 9-14, U_d 0.5 m/s, Vc 0.2 m/s at pi/4) with the thruster
# bridge in place of the emulator: an ArduSub autopilot over MAVLink 2, surge and yaw as
# MANUAL_CONTROL to ArduSub's own mixer on the SimpleROV-3 frame (two horizontal thrusters: motor
# 2 left on SERVO2, motor 1 right on SERVO1). On the autopilot (docs/thruster-protocol.md,
# "MAVLink (ArduSub) mapping"): FRAME_CONFIG = 4, JS_GAIN_DEFAULT = 1 (both take effect at
# boot), FS_PILOT_INPUT = 2, and the GCS id 255 (MAV_GCS_SYSID on ArduPilot 4.7 and later,
# SYSID_MYGCS before). The bridge checks these at connect and refuses to arm, naming the
# parameter and the fix, when one is wrong; it sets FS_PILOT_TIMEOUT and RC_OVERRIDE_TIME to its
# watchdog. This set-up goes neutral at the motors within 0.14 s of a dead bridge, with or
# without an RC receiver (measured on ArduSub SITL). The autopilot (or mavproxy) sends to this
# machine's UDP port 14550, as it would to a GCS.
extends: waypoints_current.yaml
name: hil_mavlink
description: "Way-points with current, thrusters on an ArduSub autopilot over MAVLink (real time)"
clock: {mode: realtime}
processes:
  plant: [vehicle, sensors]      # the thruster bridge keeps a process of its own
nodes:
  thrusters:
    backend: mavlink
    mavlink:
      connection: "udpin:0.0.0.0:14550"
      target_system: 1
      output: manual_control
      servo_outputs: [2, 1]
    left: &t200 {map: t200, scale: 30.0, dead_band: 5.0}
    right: *t200
