# The paper's way-point mission (Fig. 9-14, U_d 0.5 m/s, Vc 0.2 m/s at pi/4) with the thruster
# bridge in place of the emulator: an ArduSub autopilot (e.g. a BlueROV2) over MAVLink 2, one RC
# channel per thruster passed through to its motor output. On the autopilot (see
# docs/thruster-protocol.md, "MAVLink (ArduSub) mapping"): SERVO1_FUNCTION = 51 (RCIN1),
# SERVO2_FUNCTION = 52 (RCIN2), RCMAP_PITCH = 7 and RCMAP_ROLL = 8 (RC1/RC2 are then no pilot
# input), FS_PILOT_INPUT = 1 or 2, and the GCS id 255 (MAV_GCS_SYSID on ArduPilot 4.7 and later,
# SYSID_MYGCS before). The bridge checks all of these at connect and refuses to arm, naming the
# parameter, when one is wrong; it sets FS_PILOT_TIMEOUT and RC_OVERRIDE_TIME to its watchdog.
# The autopilot (or mavproxy) sends to this machine's UDP port 14550, as it would to a GCS.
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
      output: passthrough
      channels: [1, 2]
      servo_outputs: [1, 2]
    left: &t200 {map: t200, scale: 30.0, dead_band: 5.0}
    right: *t200
