"""The bridge against real ArduSub SITL, one row of docs/thruster-protocol.md's table each.

Each row boots ArduSub SITL with ``SUB_PARM`` plus the row's parameters (SIM_RC_FAIL 1 when it
has no RC receiver), runs ``hil up`` of the thruster node alone on it, arms with ``hil arm``,
commands thrust pairs with a stand-in controller process, then ends the bridge as the row
says (SIGKILL of the thrusters node, SIGSTOP of it as a cut link, SIGKILL or Ctrl-C of ``hil
up``) and watches the motors on a second MAVLink link (SERIAL1) for ``WATCH_S``: when the
thrusters reached neutral, when ArduSub disarmed, and what it said.

Runs only inside a loopback-only network namespace (SITL binds 0.0.0.0):
``unshare -n sh -c 'ip link set lo up && python tests/nodes/bridge/sitl_rows.py --out r.json'``
with ARDUSUB_BIN and SUB_PARM set; test_ardusub_sitl.py does exactly that.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
sys.path.insert(0, str(Path(__file__).parents[2]))
os.environ.setdefault("MAVLINK20", "1")

from bridge_kit import COMMANDER, bridge_up, hil_arm
from firmware_trace import MANUAL, PASSTHROUGH, boot, in_private_network
from hil_testkit import node_pid
from pymavlink import mavutil

mav = mavutil.mavlink
BRIDGE_PORT, WATCH_PORT = 14550, 14551
WATCH_S = 8.0
PHASE_S = 1.5
ARM_TIMEOUT_S = 120.0
TRANSIENT = ("checking the autopilot", "PreArm", "device not connected", "no bridge/status")
"""Refusals that pass as SITL boots (EKF, GPS) or the bridge connects: ask again."""


@dataclass(frozen=True)
class Row:
    output: str
    params: dict
    receiver: bool
    thrusts: tuple[tuple[float, float], ...] = ()
    end: str = "kill-node"
    """kill-node | stop-node (a cut link) | kill-up | interrupt-up."""


STEPS = ((300.0, 300.0), (300.0, -300.0), (-300.0, 300.0), (0.0, 0.0), (500.0, 500.0))
FULL = ((1545.0, 1545.0), (1545.0, -1197.0), (500.0, 500.0))
ROWS = {
    "passthrough-receiver-kill-node": Row("passthrough", PASSTHROUGH, True, STEPS),
    "passthrough-no-receiver": Row("passthrough", PASSTHROUGH, False, STEPS),
    "passthrough-default-rcmap": Row(
        "passthrough", {**PASSTHROUGH, "RCMAP_PITCH": 1, "RCMAP_ROLL": 2}, True, STEPS
    ),
    "manual-no-receiver-kill-node": Row("manual_control", MANUAL, False, STEPS + FULL),
    "manual-receiver-kill-node": Row("manual_control", MANUAL, True, STEPS),
    "manual-no-receiver-stop-node": Row("manual_control", MANUAL, False, STEPS[-1:], "stop-node"),
    "manual-no-receiver-kill-up": Row("manual_control", MANUAL, False, STEPS[-1:], "kill-up"),
    "manual-no-receiver-interrupt-up": Row(
        "manual_control", MANUAL, False, STEPS[-1:], "interrupt-up"
    ),
    "manual-default-gain": Row("manual_control", {**MANUAL, "JS_GAIN_DEFAULT": 0.5}, False),
}


class Watcher(threading.Thread):
    """The motors as ArduSub reports them on SERIAL1: servo outputs, armed state, texts."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{WATCH_PORT}", source_system=254)
        self.servo: list[tuple[float, tuple[int, ...]]] = []
        self.armed: list[tuple[float, bool]] = []
        self.texts: list[tuple[float, str]] = []
        self.stop = threading.Event()

    def run(self) -> None:
        next_request = 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= next_request:
                next_request = now + 1.0
                self.conn.mav.request_data_stream_send(1, 1, mav.MAV_DATA_STREAM_RC_CHANNELS, 50, 1)
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None or msg.get_srcSystem() != 1:
                continue
            now = time.monotonic()
            kind = msg.get_type()
            if kind == "SERVO_OUTPUT_RAW":
                self.servo.append((now, tuple(getattr(msg, f"servo{i}_raw") for i in range(1, 9))))
            elif kind == "HEARTBEAT" and msg.type != mav.MAV_TYPE_GCS:
                self.armed.append((now, bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)))
            elif kind == "STATUSTEXT":
                self.texts.append((now, msg.text))

    def latest(self) -> tuple[int, ...]:
        return self.servo[-1][1] if self.servo else ()


def drain(up: subprocess.Popen, log: Path) -> None:
    """Keep ``hil up``'s output flowing (a full pipe would stall it) into ``log``."""
    with log.open("w") as out:
        for line in up.stdout:
            out.write(line)
            out.flush()


def arm(path: Path) -> tuple[bool, str]:
    """``hil arm`` until it is armed or refused for a lasting reason."""
    deadline = time.monotonic() + ARM_TIMEOUT_S
    while True:
        done = hil_arm(path, timeout=10.0)
        said = (done.stderr + done.stdout).strip().splitlines()[-1:] or [""]
        if done.returncode == 0:
            return True, said[0]
        if not any(text in said[0] for text in TRANSIENT) or time.monotonic() > deadline:
            return False, said[0]
        time.sleep(2.0)


def run_row(name: str, row: Row, binary: str, defaults: str) -> dict:
    folder = Path(tempfile.mkdtemp(prefix=f"sitl-{name}-"))
    sitl = boot(binary, defaults, row.params, row.receiver, folder, [BRIDGE_PORT, WATCH_PORT])
    watcher = Watcher()
    watcher.start()
    mavlink = {"connection": f"udpin:127.0.0.1:{BRIDGE_PORT}", "output": row.output}
    path, endpoint, up = bridge_up(folder, {"backend": "mavlink", "mavlink": mavlink})
    threading.Thread(target=drain, args=(up, folder / "up.log"), daemon=True).start()
    commander = None
    result: dict = {"row": name, "output": row.output, "receiver": row.receiver, "log": str(folder)}
    try:
        armed, said = arm(path)
        result.update(armed=armed, said=said, phases=[])
        if not armed:
            time.sleep(1.0)
            result["servo"] = list(watcher.latest())
            return result
        argv = [sys.executable, str(COMMANDER), endpoint, "-"]
        commander = subprocess.Popen(argv, stdin=subprocess.PIPE, text=True)
        thrusters = (2, 1) if row.output == "manual_control" else (1, 2)
        for i, (left, right) in enumerate(row.thrusts):
            commander.stdin.write(f"{left} {right}\n")
            commander.stdin.flush()
            deadline = time.monotonic() + (20.0 if i == 0 else 0.0)  # its session opens
            while time.monotonic() < deadline and all(
                watcher.latest()[n - 1] == 1500 for n in thrusters
            ):
                time.sleep(0.05)
            time.sleep(PHASE_S)
            result["phases"].append({"thrust": [left, right], "servo": list(watcher.latest())})
        result.update(end(row, up, watcher))
        result["sitl_texts"] = [text for _, text in watcher.texts if text.startswith("ArduSub")]
    finally:
        for proc in (commander, up, sitl):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(10)
        watcher.stop.set()
    return result


def end(row: Row, up: subprocess.Popen, watcher: Watcher) -> dict:
    """End the bridge as ``row.end`` says; when the motors went neutral and ArduSub disarmed."""
    thrusters = (2, 1) if row.output == "manual_control" else (1, 2)
    pid = node_pid(up.pid, "thrusters")
    moving = any(watcher.latest()[n - 1] != 1500 for n in thrusters)
    start = time.monotonic()
    if row.end == "kill-node":
        os.kill(pid, signal.SIGKILL)
    elif row.end == "stop-node":
        os.kill(pid, signal.SIGSTOP)
    elif row.end == "kill-up":
        up.send_signal(signal.SIGKILL)
    else:
        up.send_signal(signal.SIGINT)
    time.sleep(WATCH_S)
    if row.end == "stop-node":
        os.kill(pid, signal.SIGKILL)
    neutral = next(
        (
            t
            for t, out in watcher.servo
            if t >= start and all(out[n - 1] == 1500 for n in thrusters)
        ),
        None,
    )
    said = [t for t, text in watcher.texts if t >= start and text == "Disarming motors"]
    beat = [t for t, armed in watcher.armed if t >= start and not armed]  # 1 Hz heartbeats
    disarmed = min(said[:1] + beat[:1], default=None)
    return {
        "end": row.end,
        "moving_before": moving,
        "neutral_s": None if neutral is None else round(neutral - start, 3),
        "disarm_s": None if disarmed is None else round(disarmed - start, 3),
        "texts_after": [[round(t - start, 3), text] for t, text in watcher.texts if t >= start],
        "servo_after": list(watcher.latest()),
        "samples_after": sum(1 for t, _ in watcher.servo if t >= start),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ardusub", default=os.environ.get("ARDUSUB_BIN"))
    parser.add_argument("--defaults", default=os.environ.get("SUB_PARM"))
    parser.add_argument("--out", type=Path, required=True, help="JSON file of the results")
    parser.add_argument("rows", nargs="*", default=list(ROWS), help=f"of {', '.join(ROWS)}")
    args = parser.parse_args(argv)
    if not (args.ardusub and args.defaults):
        parser.error("--ardusub and --defaults (or ARDUSUB_BIN and SUB_PARM) are needed")
    if not in_private_network():
        parser.error("run inside `unshare -n` (SITL binds 0.0.0.0)")
    results = []
    for name in args.rows:
        results.append(run_row(name, ROWS[name], args.ardusub, args.defaults))
        print(json.dumps(results[-1]), flush=True)
        args.out.write_text(json.dumps(results, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
