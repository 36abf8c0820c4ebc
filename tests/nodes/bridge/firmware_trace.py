"""Traces of ArduSub's behaviour: scripted inputs from a ground station, the outputs seen.

A scenario is the autopilot's parameters, whether it has an RC receiver, and phases: in each
the ground station (system 255) sends, at 25 Hz, RC overrides or MANUAL_CONTROL, and a
heartbeat every second, or, in a ``dead`` phase, nothing at all (a bridge killed with
SIGKILL). A trace is what came back in each phase: the servo and RC values at its end, the
armed state, the STATUSTEXTs and when the thrusters first sat at neutral.

The same ``run`` plays a scenario against real ArduSub SITL (``python firmware_trace.py
record``, inside a loopback-only network namespace, writes traces/*.json) and against the
test peer (test_firmware_traces.py), so the peer is held to what the firmware did.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

mav = mavutil.mavlink
TRACES = Path(__file__).with_name("traces")
SEND_HZ = 25.0
"""Rate of the ground station's overrides and MANUAL_CONTROL, the controller's rate."""

TEXTS = ("Lost manual control", "Arming motors", "Disarming motors", "MYGCS", "PreArm")
"""STATUSTEXTs a trace compares; the firmware's others (EKF, GPS, ...) are kept, not compared."""


@dataclass(frozen=True)
class Phase:
    name: str
    seconds: float
    override: dict[int, int] | None = None
    """RC channel -> µs for RC_CHANNELS_OVERRIDE (every other channel UINT16_MAX)."""
    manual: tuple[int, int, int, int] | None = None
    """MANUAL_CONTROL (x, y, z, r)."""
    arm: bool | None = None
    """Arm (True) or disarm (False) at the phase's start."""
    dead: bool = False
    """Send nothing, heartbeats included: the bridge died."""


@dataclass(frozen=True)
class Scenario:
    name: str
    params: dict[str, float]
    receiver: bool
    thrusters: tuple[int, int]
    """The servo outputs of the left and right thrusters."""
    phases: tuple[Phase, ...]
    notes: str = ""


NEUTRAL = {1: 1500, 2: 1500}
PASSTHROUGH = {
    "FS_GCS_TIMEOUT": 2.0,
    "SERVO1_FUNCTION": 51,
    "SERVO2_FUNCTION": 52,
    "RCMAP_PITCH": 7,
    "RCMAP_ROLL": 8,
    "FS_PILOT_INPUT": 2,
    "FS_PILOT_TIMEOUT": 0.12,
    "RC_OVERRIDE_TIME": 0.12,
}
MANUAL = {
    "FS_GCS_TIMEOUT": 2.0,
    "FRAME_CONFIG": 4,
    "SERVO1_FUNCTION": 33,
    "SERVO2_FUNCTION": 34,
    "SERVO3_FUNCTION": 35,
    "JS_GAIN_DEFAULT": 1.0,
    "FS_PILOT_INPUT": 2,
    "FS_PILOT_TIMEOUT": 0.12,
    "RC_OVERRIDE_TIME": 0.12,
}
MANUAL_NEUTRAL = (0, 0, 500, 0)
STEP_S = 0.6
DEAD_S = 3.5
"""A phase with input [s], and the watch after the bridge died: past FS_GCS_TIMEOUT (2 s)."""


def _passthrough(name: str, receiver: bool) -> Scenario:
    return Scenario(
        name,
        PASSTHROUGH,
        receiver,
        (1, 2),
        (
            Phase("connect", STEP_S, override=NEUTRAL),
            Phase("arm", STEP_S, override=NEUTRAL, arm=True),
            Phase("surge", STEP_S, override={1: 1675, 2: 1675}),
            Phase("yaw", STEP_S, override={1: 1675, 2: 1302}),
            Phase("yaw-", STEP_S, override={1: 1302, 2: 1675}),
            Phase("zero", STEP_S, override=NEUTRAL),
            Phase("again", STEP_S, override={1: 1675, 2: 1675}),
            Phase("dead", DEAD_S, dead=True),
        ),
    )


def _manual(name: str, receiver: bool, params: dict, thrusters=(2, 1)) -> Scenario:
    return Scenario(
        name,
        params,
        receiver,
        thrusters,
        (
            Phase("connect", STEP_S, manual=MANUAL_NEUTRAL),
            Phase("arm", STEP_S, manual=MANUAL_NEUTRAL, arm=True),
            Phase("surge", STEP_S, manual=(1000, 0, 500, 0)),
            Phase("yaw", STEP_S, manual=(0, 0, 500, 1000)),
            Phase("yaw-", STEP_S, manual=(0, 0, 500, -1000)),
            Phase("mixed", STEP_S, manual=(500, 0, 500, 250)),
            Phase("zero", STEP_S, manual=MANUAL_NEUTRAL),
            Phase("again", STEP_S, manual=(1000, 0, 500, 0)),
            Phase("dead", DEAD_S, dead=True),
        ),
    )


SCENARIOS = {
    s.name: s
    for s in (
        _passthrough("passthrough_no_receiver", receiver=False),
        _passthrough("passthrough_receiver", receiver=True),
        _manual("manual_no_receiver", False, MANUAL),
        _manual("manual_receiver", True, MANUAL),
        _manual(
            "manual_vectored_default_gain",
            False,
            {"FS_GCS_TIMEOUT": 2.0, "FS_PILOT_TIMEOUT": 0.12, "RC_OVERRIDE_TIME": 0.12},
            thrusters=(1, 2),
        ),
    )
}


def _send(conn, scenario: Scenario, phase: Phase) -> None:
    if phase.override is not None:
        values = [65535] * 18  # UINT16_MAX: leave alone
        for channel, value in phase.override.items():
            values[channel - 1] = value
        conn.mav.rc_channels_override_send(1, 1, *values)
    elif phase.manual is not None:
        x, y, z, r = phase.manual
        conn.mav.manual_control_send(1, x, y, z, r, 0)


def _arm(conn, arm: bool) -> None:
    conn.mav.command_long_send(
        1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1 if arm else 0, 0, 0, 0, 0, 0, 0
    )


class Watch:
    """What the autopilot says: the latest servo and RC values, armed state, texts."""

    def __init__(self, conn) -> None:
        self.conn = conn
        self.servo: list[int] = [0] * 16
        self.servo_at: list[tuple[float, tuple[int, ...]]] = []
        self.rc: list[int] = [0] * 18
        self.chancount = -1
        self.armed = False
        self.texts: list[tuple[float, str]] = []
        self.acks: list[tuple[float, int]] = []
        self.heartbeats = 0

    def poll(self, until: float) -> None:
        while True:
            remaining = until - time.monotonic()
            msg = self.conn.recv_match(blocking=True, timeout=max(0.0, min(remaining, 0.01)))
            now = time.monotonic()
            if msg is not None and msg.get_srcSystem() == 1:
                self._take(msg, now)
            if now >= until:
                return

    def _take(self, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "SERVO_OUTPUT_RAW":
            self.servo = [getattr(msg, f"servo{i}_raw", 0) for i in range(1, 17)]
            self.servo_at.append((now, tuple(self.servo)))
        elif kind == "RC_CHANNELS":
            self.rc = [getattr(msg, f"chan{i}_raw") for i in range(1, 19)]
            self.chancount = msg.chancount
        elif kind == "HEARTBEAT" and msg.type != mav.MAV_TYPE_GCS:
            self.heartbeats += 1
            self.armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "STATUSTEXT":
            self.texts.append((now, msg.text))
        elif kind == "COMMAND_ACK" and msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            self.acks.append((now, msg.result))


def _request_streams(conn) -> None:
    conn.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_RC_CHANNELS, 50, 1)
    conn.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_EXTENDED_STATUS, 2, 1)


def wait_armable(conn, watch: Watch, scenario: Scenario, timeout: float) -> float:
    """Send neutral input and heartbeats, and try to arm every 2 s until the autopilot
    accepts (SITL's EKF takes a while after boot); disarm again. Seconds it took."""
    start = time.monotonic()
    neutral = scenario.phases[0]
    next_arm = start
    while True:
        now = time.monotonic()
        assert now - start < timeout, f"not armable in {timeout:.0f} s: {watch.texts[-5:]}"
        if now >= next_arm:
            next_arm = now + 2.0
            conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            _request_streams(conn)
            _arm(conn, True)
        _send(conn, scenario, neutral)
        watch.poll(now + 1.0 / SEND_HZ)
        if watch.armed:
            break
    for _ in range(20):
        _arm(conn, False)
        _send(conn, scenario, neutral)
        watch.poll(time.monotonic() + 0.1)
        if not watch.armed:
            return time.monotonic() - start
    raise AssertionError("the autopilot did not disarm")


def run(conn, scenario: Scenario, armable_timeout: float = 90.0) -> dict:
    """Play ``scenario`` on ``conn`` (a ground station's link to the autopilot)."""
    watch = Watch(conn)
    ready = wait_armable(conn, watch, scenario, armable_timeout)
    phases = []
    last_input = time.monotonic()
    for phase in scenario.phases:
        start = time.monotonic()
        texts_before = len(watch.texts)
        servo_before = len(watch.servo_at)
        if phase.arm is not None and not phase.dead:
            _arm(conn, phase.arm)
        next_heartbeat = start
        while (now := time.monotonic()) < start + phase.seconds:
            if not phase.dead:
                if now >= next_heartbeat:
                    next_heartbeat = now + 1.0
                    conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                _send(conn, scenario, phase)
                last_input = time.monotonic()
            watch.poll(min(now + 1.0 / SEND_HZ, start + phase.seconds))
        left, right = scenario.thrusters
        neutral_at = next(
            (
                t
                for t, out in watch.servo_at[servo_before:]
                if out[left - 1] == 1500 and out[right - 1] == 1500
            ),
            None,
        )
        phases.append(
            {
                "name": phase.name,
                "servo": watch.servo[:8],
                "rc": watch.rc[:8],
                "chancount": watch.chancount,
                "armed": watch.armed,
                "texts": [
                    [round(t - (last_input if phase.dead else start), 3), text]
                    for t, text in watch.texts[texts_before:]
                ],
                "neutral_after": None
                if neutral_at is None
                else round(neutral_at - (last_input if phase.dead else start), 3),
            }
        )
    firmware = next((text for _, text in watch.texts if text.startswith("ArduSub V")), None)
    return {
        "scenario": scenario.name,
        "firmware": firmware,
        "params": scenario.params,
        "receiver": scenario.receiver,
        "thrusters": list(scenario.thrusters),
        "armable_after_s": round(ready, 1),
        "phases": phases,
    }


def compared(trace: dict) -> list[dict]:
    """The part of a trace the peer must reproduce exactly: per phase the thruster and other
    outputs, the armed state, whether a receiver shows and the failsafe texts, in order."""
    out = []
    for phase in trace["phases"]:
        texts = [text for _, text in phase["texts"] if text.startswith(TEXTS)]
        out.append(
            {
                "name": phase["name"],
                "servo": phase["servo"],
                "armed": phase["armed"],
                "receiver": phase["chancount"] > 0,
                "texts": texts,
            }
        )
    return out


# --- real ArduSub SITL, in a loopback-only network namespace ---
def boot(
    binary: str, defaults: str, params: dict, receiver: bool, folder: Path, ports: list[int]
) -> subprocess.Popen:
    """ArduSub SITL in ``folder``, booted with ``defaults`` plus ``params`` (and SIM_RC_FAIL 1
    without a receiver), SERIALn sending to udp 127.0.0.1:``ports[n]``; its output in
    sitl.log. Only inside a loopback-only network namespace: it binds 0.0.0.0."""
    parm = folder / "scenario.parm"
    params = {**params, "SIM_RC_FAIL": 0 if receiver else 1}
    parm.write_text("".join(f"{k} {v}\n" for k, v in params.items()))
    argv = [binary, "-w", "--model", "vectored", "--speedup", "1", "-I0"]
    argv += ["--home", "-35.363261,149.165230,0,0", "--defaults", f"{defaults},{parm}"]
    for n, port in enumerate(ports):
        argv += [f"--serial{n}", f"udpclient:127.0.0.1:{port}"]
    with (folder / "sitl.log").open("w") as log:
        return subprocess.Popen(argv, cwd=folder, stdout=log, stderr=subprocess.STDOUT)


@contextmanager
def sitl(binary: str, defaults: str, scenario: Scenario, port: int) -> Iterator[Path]:
    """ArduSub SITL for ``scenario`` while the block runs, SERIAL0 to ``port``."""
    folder = Path(tempfile.mkdtemp(prefix=f"sitl-{scenario.name}-"))
    proc = boot(binary, defaults, scenario.params, scenario.receiver, folder, [port])
    try:
        yield folder
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()


def in_private_network() -> bool:
    """True when this process sees no network interface but loopback (``unshare -n``)."""
    lines = Path("/proc/net/dev").read_text().splitlines()[2:]  # this network namespace's
    return [line.split(":")[0].strip() for line in lines] == ["lo"]


def record(binary: str, defaults: str, names: list[str], out: Path, firmware: str) -> None:
    assert in_private_network(), "run inside `unshare -n` (SITL binds 0.0.0.0)"
    out.mkdir(parents=True, exist_ok=True)
    for name in names:
        scenario = SCENARIOS[name]
        port = 14560
        conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=255, source_component=190
        )
        with sitl(binary, defaults, scenario, port):
            trace = run(conn, scenario)
        conn.close()
        trace["firmware"] = trace["firmware"] or firmware
        path = out / f"{name}.json"
        path.write_text(json.dumps(trace, indent=1) + "\n")
        print(f"{name}: {json.dumps(compared(trace))}", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    rec = sub.add_parser("record", help="record traces from ArduSub SITL (inside unshare -n)")
    rec.add_argument("--ardusub", default=os.environ.get("ARDUSUB_BIN"), required=False)
    rec.add_argument("--defaults", default=os.environ.get("SUB_PARM"), required=False)
    rec.add_argument("--out", type=Path, default=TRACES)
    rec.add_argument("--firmware", default="ArduSub SITL", help="what was built, for the record")
    rec.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    args = parser.parse_args(argv)
    if not args.ardusub or not args.defaults:
        parser.error("--ardusub and --defaults (or ARDUSUB_BIN and SUB_PARM) are needed")
    record(args.ardusub, args.defaults, args.scenarios, args.out, args.firmware)
    return 0


if __name__ == "__main__":
    sys.exit(main())
