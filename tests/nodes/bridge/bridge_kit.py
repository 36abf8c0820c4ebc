"""Helpers of the bridge tests: the device emulator as a process, a real-time node driver."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import yaml
from hil_testkit import children_of, gone, pick_port

from runtime import config

NS = 1_000_000_000
PREARM = "PreArm: Compass not calibrated"
"""An ArduSub arming refusal, as its STATUSTEXT says it."""


COMMANDER = Path(__file__).with_name("commander.py")
"""A stand-in controller process: ``python COMMANDER ENDPOINT F_LEFT F_RIGHT``."""


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def hil_argv() -> list[str]:
    script = Path(sys.executable).with_name("hil")
    return [str(script)] if script.exists() else [sys.executable, "-m", "runtime.cli"]


class Device:
    """``hil device-emulator --pty`` in its own process: commands on stdin, events in a log."""

    def __init__(self, folder: Path, *extra: str) -> None:
        self.link = folder / "ttyTHR0"
        self.log = folder / "device.jsonl"
        self.popen = subprocess.Popen(
            [
                *hil_argv(),
                "device-emulator",
                "--pty",
                "--link",
                str(self.link),
                "--log",
                str(self.log),
                *extra,
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        self.lines: list[str] = []
        self._got = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()
        self.wait_line("ready")

    def _read(self) -> None:
        for line in self.popen.stdout:
            with self._got:
                self.lines.append(line.strip())
                self._got.notify_all()

    def wait_line(self, text: str, timeout: float = 10.0) -> str:
        deadline = time.monotonic() + timeout
        with self._got:
            while True:
                for line in self.lines:
                    if line == text or line.startswith(text + " "):
                        self.lines.remove(line)
                        return line
                remaining = deadline - time.monotonic()
                assert remaining > 0, f"device never said {text!r}: {self.lines}"
                self._got.wait(remaining)

    def send(self, command: str) -> None:
        self.popen.stdin.write(command + "\n")
        self.popen.stdin.flush()
        self.wait_line(f"ok {command}")

    def events(self, kind: str | None = None, after_ns: int = 0) -> list[dict]:
        records = [json.loads(line) for line in self.log.read_text().splitlines() if line]
        return [
            r for r in records if (kind is None or r["event"] == kind) and r["t_ns"] >= after_ns
        ]

    def wait_event(self, kind: str, after_ns: int = 0, timeout: float = 2.0, **match) -> dict:
        """The first ``kind`` event after ``after_ns`` whose fields equal ``match``."""
        deadline = time.monotonic() + timeout
        while True:
            for record in self.events(kind, after_ns):
                if all(record.get(k) == v for k, v in match.items()):
                    return record
            assert time.monotonic() < deadline, f"no {kind} {match} event: {self.events()[-5:]}"
            time.sleep(0.01)

    def stop(self) -> None:
        if self.popen.poll() is None:
            self.popen.terminate()
            self.popen.wait(timeout=5)


def bridge_stack(backend: str, **sections) -> dict:
    """A one-node stack: the thruster node on ``backend`` in real time, maps scaled to 1500 N."""
    thrusters = {
        "backend": backend,
        "rate": 50,
        "left": {"map": "t200", "scale": 30.0},
        "right": {"map": "t200", "scale": 30.0},
        **sections,
    }
    return {"name": "bridge-test", "clock": {"mode": "realtime"}, "nodes": {"thrusters": thrusters}}


class Driver:
    """Steps one node on absolute wall-clock deadlines, as the real-time loop of a node process
    does; the test plays the other nodes by handing in messages stamped with the wall clock."""

    def __init__(self, stack: dict) -> None:
        self.node = config.from_dict(stack).build("thrusters")
        self.epoch_ns = time.time_ns()
        self.node.epoch_ns = self.epoch_ns
        self.period = 1.0 / self.node.rate
        self.k = 0
        self.inputs: dict[str, list[dict]] = {topic: [] for topic in self.node.inputs}
        self.seq = 0
        self.outputs: list[dict] = []
        self.lateness: list[float] = []
        """Wall time [s] by which step k started after its deadline (this loop's own jitter)."""

    def message(self, topic: str, payload: dict, t_ns: int | None = None) -> int:
        """Hand in ``payload`` on ``topic`` stamped now (or at wall time ``t_ns``)."""
        t_ns = time.time_ns() if t_ns is None else t_ns
        stamp = {"sec": t_ns // NS, "nsec": t_ns % NS}
        self.inputs[topic].append({"stamp": stamp, "seq": self.seq, **payload})
        self.seq += 1
        return t_ns

    def command(self, thrust: list[float]) -> None:
        self.message(
            "thrusters/cmd", {"tau_u": 0.0, "tau_r": 0.0, "thrust": thrust, "failsafe": False}
        )

    def run(self, seconds: float, each: Callable[[Driver], None] | None = None) -> dict:
        """Step for ``seconds``, calling ``each(self)`` before every step; the last outputs."""
        end = self.k + round(seconds / self.period)
        out: dict = {}
        while self.k < end:
            deadline = self.epoch_ns + round(self.k * self.period * NS)
            delay = (deadline - time.time_ns()) / NS
            if delay > 0:
                time.sleep(delay)
            if each is not None:
                each(self)
            t = self.k * self.period
            visible = {  # the latest message stamped strictly before t, as the runtime gives
                topic: next((m for m in reversed(ms) if self.node.stamp_time(m) < t), None)
                for topic, ms in self.inputs.items()
            }
            self.lateness.append(max(0.0, (time.time_ns() - deadline) / NS))
            out = self.node.step(t, visible)
            self.outputs.append(out)
            self.k += 1
        return out

    def run_until(
        self, done: Callable[[Driver], bool], timeout: float, each: Callable[[Driver], None]
    ) -> None:
        """Step until ``done(self)`` holds (checked after every step), failing after ``timeout``
        seconds of steps: for what the peer's answers decide, which a loaded machine delays."""
        end = self.k + round(timeout / self.period)
        while not (self.outputs and done(self)):
            assert self.k < end, f"not done after {timeout} s: {self.status()}"
            self.run(self.period, each)

    def checked(self) -> bool:
        """Connected, and the backend's checks of the device (parameters) are done."""
        return self.status()["connected"] and not self.node.backend.checking()

    def status(self) -> dict:
        """The latest bridge/status published."""
        return next(o["bridge/status"] for o in reversed(self.outputs) if "bridge/status" in o)

    def arm(self, arm: bool = True) -> None:
        self.message("safety/arm", {"arm": arm, "source": "test"})

    def close(self) -> None:
        self.node.close()


def write_bridge_stack(folder: Path, thrusters: dict) -> tuple[Path, str]:
    """A stack file of the thruster node alone (the test plays the controller), and its
    router's endpoint."""
    endpoint = f"tcp/127.0.0.1:{pick_port()}"
    stack = {
        "name": "bridge",
        "clock": {"mode": "realtime"},
        "zenoh": {"listen": [endpoint]},
        "nodes": {"thrusters": {"left": {"scale": 30.0}, "right": {"scale": 30.0}, **thrusters}},
    }
    path = folder / "bridge.yaml"
    path.write_text(yaml.safe_dump(stack))
    return path, endpoint


def start_up(path: Path) -> subprocess.Popen:
    """``hil up STACK --no-record``, its output on a pipe."""
    return subprocess.Popen(
        [*hil_argv(), "up", str(path), "--no-record"], cwd=path.parent, stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip


def bridge_up(folder: Path, thrusters: dict) -> tuple[Path, str, subprocess.Popen]:
    """``hil up`` of ``write_bridge_stack``."""
    path, endpoint = write_bridge_stack(folder, thrusters)
    return path, endpoint, start_up(path)


def hil_arm(path: Path, timeout: float = 20.0) -> subprocess.CompletedProcess:
    """``hil arm``; the router is up, so its session may take up to ``timeout`` to open (a
    loaded machine), not the tool's default of a few seconds."""
    return subprocess.run(
        [*hil_argv(), "arm", str(path), "--timeout", str(timeout)],
        capture_output=True, text=True, timeout=timeout + 10, cwd=path.parent,
        env={**os.environ, "HIL_CONNECT_TIMEOUT": str(timeout)},
    )  # fmt: skip


def kill_up(up: subprocess.Popen) -> tuple[int, float]:
    """SIGKILL ``hil up``; the wall time [ns] of the kill and how long its children lived on."""
    children = list(children_of(up.pid))
    assert children, "hil up has no children"
    killed = time.time_ns()
    start = time.monotonic()
    up.send_signal(signal.SIGKILL)
    up.wait(10)
    while not all(gone(pid) for pid in children):
        assert time.monotonic() - start < 5.0, f"children left: {children}"
        time.sleep(0.01)
    return killed, time.monotonic() - start
