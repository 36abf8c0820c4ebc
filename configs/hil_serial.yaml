# The paper's way-point mission (Fig. 9-14, U_d 0.5 m/s, Vc 0.2 m/s at pi/4) with the thruster
# bridge in place of the emulator: a thruster microcontroller on a serial line (protocol in
# docs/thruster-protocol.md). Hardware runs on the wall clock only, so the clock is realtime.
# Bench or HIL without hardware: `hil device-emulator --pty --link /tmp/ttyTHR0` in one shell,
# `hil up hil_serial --set nodes.thrusters.serial.port=/tmp/ttyTHR0` in another, then `hil arm`.
# The T200-like map is scaled by 30 so that one bench thruster stands in for a Sirene-class one
# (about 1545 N forward, 1197 N reverse).
extends: waypoints_current.yaml
name: hil_serial
description: "Way-points with current, thrusters on a serial bridge (real time)"
clock: {mode: realtime}
processes:
  plant: [vehicle, sensors]      # the thruster bridge keeps a process of its own
nodes:
  thrusters:
    backend: serial
    serial: {port: /dev/ttyUSB0, baud: 115200, setpoint: pwm, link_timeout: 0.5}
    left: &t200 {map: t200, scale: 30.0, dead_band: 5.0}
    right: *t200
