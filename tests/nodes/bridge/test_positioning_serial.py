"""A shortened dynamic-positioning run in real time with the thrusters on the serial bridge
(device emulator on a pty) completes, as the same run does with the emulated thrusters."""

from __future__ import annotations

import socket
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
import yaml
from bridge_kit import Device, hil_argv

CONFIGS = Path(__file__).resolve().parents[3] / "configs"


def short_positioning(folder: Path, backend: str, link: Path) -> Path:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    stack = {
        "extends": str(CONFIGS / "positioning.yaml"),
        "name": f"positioning_short_{backend}",
        "clock": {"mode": "realtime", "duration": 60},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"]},
        "vehicle": {"initial": {"x": -4.0, "y": 0, "psi": 0, "u_r": 0, "v_r": 0, "r": 0}},
        "nodes": {
            "thrusters": {
                "backend": backend,
                "serial": {"port": str(link)},
                "left": {"map": "t200", "scale": 30.0},
                "right": {"map": "t200", "scale": 30.0},
            },
            "supervisor": {"arrive_radius": 2.0, "hold": 2.0, "timeout": 50},
            "visualizer": {"enabled": False},
        },
    }
    path = folder / f"{backend}.yaml"
    path.write_text(yaml.safe_dump(stack))
    return path


def run_up(path: Path, folder: Path, arm: bool) -> subprocess.CompletedProcess:
    up = subprocess.Popen(
        [*hil_argv(), "up", str(path), "--no-record"],
        cwd=folder,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        text=True,
    )
    try:
        if arm:
            armed = subprocess.run(
                [*hil_argv(), "arm", str(path), "--timeout", "30"],
                capture_output=True,
                text=True,
                timeout=40,
                cwd=folder,
            )
            assert armed.returncode == 0, armed.stdout + armed.stderr
        out, _ = up.communicate(timeout=90)
    finally:
        if up.poll() is None:
            up.kill()
            up.wait()
    return subprocess.CompletedProcess(up.args, up.returncode, out, "")


@pytest.mark.slow
@pytest.mark.cores(0.5)  # a real-time stack on an emulated serial line (0.55 cores)
def test_short_positioning_completes_on_the_serial_bridge_as_emulated(tmp_path):
    device = Device(tmp_path)
    with ThreadPoolExecutor(1) as beside:  # the two real-time runs at once: each mostly waits
        other = beside.submit(
            run_up, short_positioning(tmp_path, "emulated", device.link), tmp_path, arm=False
        )
        try:
            serial = run_up(short_positioning(tmp_path, "serial", device.link), tmp_path, arm=True)
        finally:
            device.stop()
        emulated = other.result()
    for run in (serial, emulated):
        assert run.returncode == 0, run.stdout[-3000:]
        assert "complete: within 2 m for 2 s" in run.stdout, run.stdout[-3000:]
    moved = [e for e in device.events("setpoint") if e["armed"] and e["values"] != [1500, 1500]]
    assert len(moved) > 50  # the device really drove the thrusters
    print(serial.stdout.splitlines()[-1], "|", emulated.stdout.splitlines()[-1])
