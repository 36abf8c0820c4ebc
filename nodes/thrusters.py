"""The thruster node: the same node for every backend (emulated, serial, mavlink).

The node owns the safety rules of DESIGN.md; the backend (nodes/bridge/) only moves thrusters.
Each step, in this order of precedence:

1. ``safety/estop`` engaged: zero thrust, disarmed, arming refused (wins over everything).
   (The emulated backend listens to ``safety/*`` only with ``safety_inputs: true``: those
   topics come from tools such as ``hil arm``, not from a node of the stack.)
2. Not armed, or arming not yet confirmed by the device: zero thrust (an output the device does
   not gate by its own armed state, such as an autopilot's RC pass-through, moves only once
   the device said it armed). Hardware backends start disarmed, and disarm on any fault (device
   fault bits, a lost link, a device that disarms itself or does not confirm arming within
   ``arm_timeout``, or refuses the arm); the backend may also refuse an arm before asking the
   device (``not_ready``: e.g. an autopilot parameter is wrong), and a lasting refusal is
   named in ``bridge/status`` ``refusal``; only a new ``safety/arm`` message (``hil arm``)
   arms again. The emulated pair starts armed, since it moves nothing real.
3. Watchdog: a command ``watchdog`` [s] old or older (default three periods of the stack's
   controller) or marked failsafe gives zero thrust, and ``watchdog`` is reported true: at
   the first step at which the last command is that old, counted in whole nanoseconds (a
   step that falls exactly ``watchdog`` after a command's stamp zeroes, not the next one).
4. Otherwise the commanded thrust, clipped to each thruster's limits (saturation flags), and
   changed by at most ``slew_rate`` [N/s] per step. Zeroing (1-3) is immediate, not slewed.

``thrusters/state`` reports the thrust the backend says is applied (for hardware: estimated
from telemetry through the inverse thrust map); ``bridge/status`` reports link, arming and
safety state at ``status_rate`` and at every change. Hardware backends run on the wall clock
only: such a stack refuses ``clock.mode: lockstep`` at load.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

from nodes.bridge.backend import BackendTelemetry, EmulatedBackend, ThrusterBackend
from nodes.bridge.mavlink_backend import MAVLINK_SCHEMA, MavlinkBackend
from nodes.bridge.serial_backend import SERIAL_SCHEMA, SerialBackend
from nodes.bridge.thrustmap import MAP_SCHEMA, ThrustMap
from nodes.common import clip_words, number, rate, vehicle_params
from nodes.faults import THRUSTER_FAULTS, ThrusterFaults
from nodes.math import thrusters as thr
from runtime.config import parse_clock
from runtime.node import NS, Node, NodeSpec

log = logging.getLogger("hil.thrusters")

WATCHDOG_PERIODS = 3
"""Default watchdog: this many periods of the controller (0.12 s at 25 Hz)."""


def _emulated(params: Mapping[str, Any], thruster: thr.ThrusterParams, dt: float):
    return EmulatedBackend(thruster, dt)


def _maps(params: Mapping[str, Any]) -> list[ThrustMap]:
    return [ThrustMap.from_config(params[side]) for side in ("left", "right")]


def _serial(params: Mapping[str, Any], thruster: thr.ThrusterParams, dt: float):
    return SerialBackend(params["serial"], _maps(params))


def _mavlink(params: Mapping[str, Any], thruster: thr.ThrusterParams, dt: float):
    return MavlinkBackend(params["mavlink"], _maps(params))


BACKENDS = {"emulated": _emulated, "serial": _serial, "mavlink": _mavlink}
"""Factories by ``nodes.thrusters.backend`` (pymavlink is imported only when a mavlink
backend opens its link)."""

HARDWARE = frozenset({"serial", "mavlink"})
"""Backends that move real thrusters."""


def make_backend(
    name: str, params: Mapping[str, Any], thruster: thr.ThrusterParams, dt: float
) -> ThrusterBackend:
    """The backend ``name`` configured from the node's parameters (nothing is opened yet)."""
    if name not in BACKENDS:
        raise ValueError(f"backend: expected one of {sorted(BACKENDS)}, got {name!r}")
    return BACKENDS[name](params, thruster, dt)


def controller_rate(stack: Mapping[str, Any]) -> float:
    """Rate [Hz] of the stack's controller node (type or name ``controller``), else 25 Hz."""
    for name, section in (stack.get("nodes") or {}).items():
        if isinstance(section, Mapping) and "controller" in (section.get("type", name), name):
            return float(section.get("rate", 25.0))
    return 25.0


class Thrusters(Node):
    """Turns ``thrusters/cmd`` into thrust on a backend and reports ``thrusters/state``."""

    PARAMS = {
        "type": "object",
        "properties": {
            "rate": rate(50),
            "backend": {
                "type": "string",
                "enum": ["emulated", *sorted(HARDWARE)],
                "default": "emulated",
            },
            "time_constant": number(
                "emulated: first-order lag of each thruster [s]", 0.2, minimum=0
            ),
            "watchdog": number(
                "command age that zeroes thrust [s] (default 3 controller periods)",
                exclusive_minimum=0,
            ),
            "slew_rate": number(
                "largest change of thrust per second [N/s] (default: none when emulated, "
                "4 x the larger limit for hardware)",
                exclusive_minimum=0,
            ),
            "arm_timeout": number(
                "time the device may take to confirm arming [s]", 3.0, exclusive_minimum=0
            ),
            "safety_inputs": {
                "type": "boolean",
                "default": False,
                "description": "emulated: also obey safety/arm and safety/estop (hardware always)",
            },
            "status_rate": number("bridge/status rate [Hz]", 5, exclusive_minimum=0),
            "left": MAP_SCHEMA,
            "right": MAP_SCHEMA,
            "serial": SERIAL_SCHEMA,
            "mavlink": MAVLINK_SCHEMA,
            "faults": THRUSTER_FAULTS,
        },
    }

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        p = self.params
        self.declare_rate(p["rate"])
        self.declare_input("thrusters/cmd", "auv.ThrusterCmd")
        self.declare_output("thrusters/state", "auv.ThrusterState", rate=self.rate)
        self.declare_output("bridge/status", "auv.BridgeStatus", rate=p["status_rate"])
        self.backend_name = p["backend"]
        self.hardware = self.backend_name in HARDWARE
        if self.hardware or p["safety_inputs"]:
            self.declare_input("safety/arm", "auv.ArmCommand")
            self.declare_input("safety/estop", "auv.EStop")
        if self.hardware:
            mode = spec.stack.get("clock", {}).get("mode", "lockstep")
            clock, warp = parse_clock(mode) if mode != "inprocess" else (mode, 0.0)
            if clock != "realtime" or warp != 1.0:
                raise ValueError(
                    f"backend: {self.backend_name} drives real thrusters, which run on the wall "
                    f"clock only, but clock.mode is {mode!r}: use --clock realtime"
                )
        model = vehicle_params(spec.stack)
        self.thruster = thr.ThrusterParams(
            thrust_max=model.thrust_max,
            arm=model.thruster_arm,
            time_constant=p["time_constant"],
        )
        self.dt = 1.0 / self.rate
        self.backend = make_backend(self.backend_name, p, self.thruster, self.dt)
        self.limits = self.backend.limits()
        self.watchdog = float(p.get("watchdog") or WATCHDOG_PERIODS / controller_rate(spec.stack))
        self.watchdog_ns = round(self.watchdog * NS)
        self.backend.set_watchdog(self.watchdog)
        default_slew = 4.0 * max(abs(x) for pair in self.limits for x in pair)
        self.slew_rate = p.get("slew_rate") or (default_slew if self.hardware else None)
        # declared state of the safety logic
        self.armed = not self.hardware
        self.armed_since: float | None = None
        self.confirmed = not self.hardware
        self.reason = "disarmed at start" if self.hardware else "emulated thrusters"
        self.refusal = ""
        self.connected = not self.hardware
        self.command: list[float] = [0.0, 0.0]
        self.last_arm_ns: int | None = None
        self.last_status: tuple | None = None
        self.faults = ThrusterFaults.declare(self)

    # --- safety ---
    def _disarm(self, t: float, reason: str) -> None:
        if self.armed or reason != self.reason:
            log.warning("%s: disarmed at t = %.3f s: %s", self.name, t, reason)
        self.armed = False
        self.confirmed = False
        self.reason = reason
        self.backend.disarm(t)

    def _arm_request(self, t: float, message: dict, estop: bool) -> None:
        if not message["arm"]:
            self._disarm(t, f"disarmed by {message['source'] or 'request'}")
        elif estop:
            self.reason = "arm refused: e-stop engaged"
        elif not self.backend.is_connected():
            self.reason = "arm refused: device not connected"
        elif (why := self.backend.not_ready()) is not None:
            self.reason = f"arm refused: {why}"
            self.refusal = "" if self.backend.checking() else why
            log.warning("%s: %s", self.name, self.reason)
        elif not self.armed:
            log.info("%s: armed at t = %.3f s by %s", self.name, t, message["source"])
            self.refusal = ""
            self.armed = True
            self.confirmed = not self.hardware
            self.armed_since = t
            self.reason = f"arming requested by {message['source'] or 'request'}"
            self.backend.arm(t)

    def _supervise(self, t: float, tel: BackendTelemetry) -> None:
        """Confirm arming, or disarm: device faults, a device that disarmed itself or never
        armed within ``arm_timeout``. Until confirmed, faults latched before the ARM count not."""
        if not (self.armed and self.hardware):
            return
        refused = self.backend.refusal()
        if refused is not None:
            self.refusal = refused
            self._disarm(t, f"arm refused: {refused}")
            return
        if self.confirmed:
            if tel.faults:
                self._disarm(t, f"device fault: {', '.join(tel.faults)}")
            elif not tel.armed:
                self._disarm(t, "the device disarmed itself")
        elif tel.armed and not tel.faults:
            self.confirmed = True
            self.reason = self.reason.replace("arming requested", "armed")
        elif t - (self.armed_since or t) > self.params["arm_timeout"]:
            faults = f" (faults: {', '.join(tel.faults)})" if tel.faults else ""
            self._disarm(t, f"the device did not confirm arming{faults}")

    def _new(self, message: dict | None) -> bool:
        """True once per arm message (by stamp): a held message is not a new request."""
        if message is None:
            return False
        stamp = message["stamp"]["sec"] * 1_000_000_000 + message["stamp"]["nsec"]
        if self.last_arm_ns is not None and stamp <= self.last_arm_ns:
            return False
        self.last_arm_ns = stamp
        return True

    def _limit(self, target: list[float]) -> tuple[list[float], list[bool]]:
        """Clip to each thruster's limits, then limit the slew rate. A thruster is flagged
        saturated when its setpoint is at or beyond a limit (the controller already clips)."""
        out, saturated = [], []
        slew = self.slew_rate
        step = 0.0 if slew is None else slew * self.dt
        for F, (lo, hi), previous in zip(target, self.limits, self.command, strict=True):
            clipped = min(max(F, lo), hi)
            saturated.append(not lo < F < hi)
            if slew is not None:
                clipped = min(max(clipped, previous - step), previous + step)
            out.append(clipped)
        return out, saturated

    # --- the step ---
    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        backend = self.backend
        backend.service(t)
        connected = backend.is_connected()
        if connected != self.connected:
            if connected and self.hardware:
                log.info("%s: device connected at t = %.3f s", self.name, t)
                backend.disarm(t)
                if self.reason == "device link lost":
                    self.reason = "device reconnected after a lost link: disarmed until armed"
            elif self.hardware:
                self._disarm(t, "device link lost")
            self.connected = connected
        estop_msg = inputs.get("safety/estop")
        estop = bool(estop_msg and estop_msg["engaged"])
        if estop and self.armed:
            self._disarm(t, f"e-stop by {estop_msg['source'] or 'request'}")
        arm_msg = inputs.get("safety/arm")
        if arm_msg is not None and self._new(arm_msg):
            self._arm_request(t, arm_msg, estop)
        if self.hardware:
            self._supervise(t, backend.read_telemetry())

        cmd = inputs["thrusters/cmd"]
        stale = cmd is None or round((t - self.stamp_time(cmd)) * NS) >= self.watchdog_ns
        if estop or not (self.armed and self.confirmed) or stale or cmd["failsafe"]:
            self.command, saturated = [0.0, 0.0], [False, False]
        else:
            self.command, saturated = self._limit(cmd["thrust"])
        backend.set_thrust(t, self.faults.thrust(t, inputs, self.command))
        tel = backend.read_telemetry()
        thrust = tel.thrust
        tau_u, tau_r = thr.forces_to_tau(thrust[0], thrust[1], self.thruster)
        watchdog = bool(stale and cmd is not None)
        out = {
            "thrusters/state": {
                "thrust": list(thrust),
                "tau_u": tau_u,
                "tau_r": tau_r,
                "saturated": saturated,
                "watchdog": watchdog,
            }
        }
        state = self._state(estop)
        key = (state, clip_words(self.reason), tel.armed, watchdog, tuple(tel.faults))
        if key != self.last_status or self.due(t, self.params["status_rate"]):
            self.last_status = key
            status = self._status(tel, estop, watchdog, state)
            status["faults"] = list(status["faults"])
            out["bridge/status"] = status
        return self.faults.publish(out)

    def _state(self, estop: bool) -> str:
        """The ``bridge/status`` state: estop, disconnected, disarmed, arming or armed."""
        if estop:
            return "estop"
        if not self.connected:
            return "disconnected"
        if not self.armed:
            return "disarmed"
        return "armed" if self.confirmed else "arming"

    def _status(
        self, tel: BackendTelemetry, estop: bool, watchdog: bool, state: str | None = None
    ) -> dict:
        counters = tel.counters
        return {
            "backend": self.backend_name,
            "state": self._state(estop) if state is None else state,
            "reason": clip_words(self.reason),
            "refusal": clip_words(self.refusal),
            "connected": self.connected,
            "armed": self.armed,
            "device_armed": tel.armed,
            "estop": estop,
            "watchdog": watchdog,
            "faults": tuple(tel.faults),
            "command": list(self.command),
            "setpoint": [float(x) for x in tel.setpoint] or [0.0, 0.0],
            "rpm": list(tel.rpm) if tel.rpm else [0.0, 0.0],
            "current": list(tel.current) if tel.current else [0.0, 0.0],
            "voltage": tel.voltage or 0.0,
            "link_losses": counters.get("link_losses", 0),
            "reconnects": counters.get("reconnects", 0),
            "crc_errors": counters.get("crc_errors", 0),
            "malformed": counters.get("malformed", 0) + counters.get("length_errors", 0),
        }

    def close(self) -> None:
        """Zero thrust and disarm (hardware: on the device), then release the link."""
        self.command = [0.0, 0.0]
        if self.hardware:
            log.info("%s: shutdown: zero thrust, disarm", self.name)
        self.backend.close()
