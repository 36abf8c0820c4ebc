"""The bridge's ``hil`` subcommands: ``arm``, ``estop`` and ``device-emulator``.

They reach ``hil`` through the ``auv_hil.commands`` entry point (runtime/ never imports
nodes/). ``hil arm`` and ``hil estop`` publish one message and repeat it until
``bridge/status`` confirms, so a lost sample or a bridge that is still starting is no problem;
they exit 0 once confirmed, 1 with the bridge's reason otherwise: at once when ``bridge/status``
names a lasting ``refusal`` (the device's own, e.g. ArduSub's "PreArm: ..." text, or a wrong
autopilot parameter); and, as every tool, 4 when no router answers (see the README's exit codes).
"""

from __future__ import annotations

import argparse
import getpass
import json
import queue
import socket
import sys
import time
from typing import Any

REPEAT_S = 0.25
"""Time between repeats of an unconfirmed arm or e-stop message [s]."""

REFUSAL_AFTER_S = 1.0
"""A refusal on ``bridge/status`` counts only this long after the first request [s], so that a
refusal of an earlier request still on the status does not answer this one."""


def add_parsers(subparsers: Any) -> None:
    """Register the bridge's subcommands on ``hil``'s subparsers (without importing what
    runs them: every ``hil`` command that reads the plug-ins pays for what this imports)."""
    from runtime import cli

    for name, helptext in (
        ("arm", "arm the thruster bridge (or --disarm) and wait until it confirms"),
        ("estop", "engage the e-stop (or --release) and wait until the bridge confirms"),
    ):
        p = subparsers.add_parser(name, help=helptext)
        p.add_argument("config", nargs="?", help="take vehicle id and endpoints from this stack")
        if name == "arm":
            p.add_argument("--disarm", action="store_true", help="disarm instead")
        else:
            p.add_argument("--release", action="store_true", help="release the e-stop")
            p.add_argument("--reason", default="", help="why (logged by the bridge)")
        p.add_argument("--vehicle", help="vehicle id (default: the stack's, or sirene)")
        p.add_argument(
            "--connect", metavar="ENDPOINTS", help="router endpoints (default: the stack's)"
        )
        p.add_argument("--timeout", type=cli.positive, default=5.0, help="give up after S seconds")
        cli.tool_login_arg(p)
        p.set_defaults(func=cmd_arm if name == "arm" else cmd_estop)
    p = subparsers.add_parser(
        "device-emulator", help="emulate a thruster microcontroller on a pseudo-terminal"
    )
    p.add_argument("--pty", action="store_true", required=True, help="serve on a new pty")
    p.add_argument("--link", help="keep a symlink to the pty's slave at this path")
    p.add_argument("--log", help="append device events as JSON lines to this file")
    p.add_argument("--map", default="t200", help="thrust map (shipped name or YAML path)")
    p.add_argument("--thrusters", type=int, default=2, help="number of thrusters")
    p.add_argument("--telemetry-rate", type=float, default=50.0, help="[Hz]")
    p.add_argument("--comm-timeout", type=float, default=0.5, help="firmware watchdog [s]")
    p.add_argument("--time-constant", type=float, default=0.1, help="shaft speed lag [s]")
    p.add_argument("--duration", type=float, help="exit after this long [s]")
    p.add_argument("--seed", type=int, default=0, help="seed of the garbage generator")
    p.set_defaults(func=cmd_device_emulator)


def cmd_device_emulator(args: argparse.Namespace) -> int:
    """``hil device-emulator``: nodes/bridge/device_emulator.py."""
    from nodes.bridge import device_emulator

    return device_emulator.cmd_device_emulator(args)


def _source() -> str:
    return f"{getpass.getuser()}@{socket.gethostname()}"[:80]


def _target(args: argparse.Namespace) -> tuple[dict, str]:
    from runtime import cli
    from runtime import config as config_mod

    zenoh_section: dict = {"listen": ["tcp/127.0.0.1:7447"]}
    vehicle = "sirene"
    if args.config:
        stack = config_mod.load(cli.find_config(args.config), cli.parse_sets(args.set or []))
        zenoh_section, vehicle = stack.config["zenoh"], stack.vehicle
    return zenoh_section, args.vehicle or vehicle


def publish_until(
    args: argparse.Namespace,
    topic: str,
    type_name: str,
    payload: dict,
    confirmed: Any,
    refused: Any = None,
) -> int:
    """Publish ``payload`` on ``topic`` every REPEAT_S until ``confirmed(status)`` is true for a
    ``bridge/status`` message (exit 0), ``refused(status)`` is (exit 1, from REFUSAL_AFTER_S on),
    or ``args.timeout`` passes (exit 1). The timeout covers the wait for the router too (at
    least the tools' own): ``hil arm`` started beside ``hil up`` waits for it to come up. Tools
    may read wall time: the stamp is the wall clock, which is the run clock of a real-time run."""
    from runtime import keys, transport
    from runtime.cli import TOOL_CONNECT_TIMEOUT_S, tool_client
    from runtime.codec import Registry

    zenoh_section, vehicle = _target(args)
    registry = Registry()
    statuses: queue.Queue = queue.Queue()  # read with a timeout: Orchestrator.requests
    last: dict | None = None
    deadline = time.monotonic() + args.timeout
    wait = max(args.timeout, TOOL_CONNECT_TIMEOUT_S)
    with tool_client(transport.as_tool(zenoh_section), args.connect, wait) as s:
        sub = s.declare_subscriber(
            keys.data(vehicle, "bridge/status"), lambda x: statuses.put(x.payload.to_bytes())
        )
        pub = transport.reliable_publisher(s, keys.data(vehicle, topic))
        started = time.monotonic()
        seq = 0
        while time.monotonic() < deadline:
            pub.put(registry.encode(type_name, payload, time.time_ns(), seq))
            seq += 1
            repeat = time.monotonic() + REPEAT_S
            while time.monotonic() < repeat:
                try:
                    last = json.loads(statuses.get(timeout=max(0.0, repeat - time.monotonic())))
                except queue.Empty:
                    break
                if confirmed(last):
                    print(f"{topic}: confirmed: {last['state']} ({last['reason']})")
                    del sub
                    return 0
                late = time.monotonic() - started >= REFUSAL_AFTER_S
                if refused is not None and late and refused(last):
                    print(f"{topic}: refused: {last['reason']}", file=sys.stderr)
                    del sub
                    return 1
        del sub
    why = f"{last['state']}: {last['reason']}" if last else "no bridge/status heard"
    print(f"{topic}: not confirmed within {args.timeout:g} s ({why})", file=sys.stderr)
    return 1


def cmd_arm(args: argparse.Namespace) -> int:
    arm = not args.disarm
    payload = {"arm": arm, "source": _source()}

    def confirmed(status: dict) -> bool:
        return status["state"] == "armed" if arm else not status["armed"]

    def refused(status: dict) -> bool:
        return arm and bool(status.get("refusal"))

    return publish_until(args, "safety/arm", "auv.ArmCommand", payload, confirmed, refused)


def cmd_estop(args: argparse.Namespace) -> int:
    engaged = not args.release
    payload = {"engaged": engaged, "source": _source(), "reason": args.reason}

    def confirmed(status: dict) -> bool:
        return status["estop"] == engaged

    return publish_until(args, "safety/estop", "auv.EStop", payload, confirmed)
