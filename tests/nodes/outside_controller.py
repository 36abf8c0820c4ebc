"""A controller process written against docs/wire.md alone: it imports nothing of auv-hil, only
eclipse-zenoh, json and the standard library, as a program in another language would.

It takes the ``controller`` node's place in a running real-time stack (``hil up --clock
realtime --only <every other node>``): logs its liveliness token, waits for the clock, steps at
25 Hz on the run's grid, reads ``nav/state`` and ``mission/target``, publishes
``thrusters/cmd`` and ``control/debug`` with stamp, seq and attachment, ``stats/controller``
once a second, and exits when the orchestrator says stop. ``--bad-every N`` sends, after every
N-th command, one more that breaks the schema (a string for ``tau_u``, thrust out of range).

    python outside_controller.py --connect tcp/127.0.0.1:7447 [--bad-every N]
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import threading
import time

import zenoh

NS = 1_000_000_000
RATE_HZ = 25
THRUST_MAX = 1500.0  # N per thruster
ARM = 0.6  # m
K_PSI, K_R, K_U, SLOW_DOWN = 1500.0, 6000.0, 3000.0, 2.0


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def law(nav: dict | None, target: dict | None) -> tuple[float, float, bool]:
    """(tau_u [N], tau_r [N m], failsafe): heading for the way-point, surge ramped near it."""
    if nav is None or target is None or target["mode"] == "hold":
        return 0.0, 0.0, True
    dx, dy = target["p_sigma"][0] - nav["x"], target["p_sigma"][1] - nav["y"]
    heading_error = wrap(math.atan2(dy, dx) - nav["psi"])
    ramp = min(1.0, math.hypot(dx, dy) / SLOW_DOWN)
    u_d = target["U_d"] * ramp * max(0.0, math.cos(heading_error))
    return K_U * (u_d - nav["u_r"]), K_PSI * heading_error - K_R * nav["r"], False


def allocate(tau_u: float, tau_r: float) -> tuple[float, float]:
    """Left and right thrust [N] for (tau_u, tau_r), clipped to the thrusters' limit."""
    left, right = 0.5 * tau_u - 0.5 * tau_r / ARM, 0.5 * tau_u + 0.5 * tau_r / ARM
    return tuple(max(-THRUST_MAX, min(THRUST_MAX, f)) for f in (left, right))


class Latest:
    """The latest message of each subscribed topic, with the stamp [ns] it carries."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.messages: dict[str, tuple[int, dict]] = {}

    def keep(self, topic: str, sample: zenoh.Sample) -> None:
        try:
            message = json.loads(sample.payload.to_bytes())
            stamp = message["stamp"]["sec"] * NS + message["stamp"]["nsec"]
        except (ValueError, KeyError, TypeError):
            return  # untrusted input: dropped
        with self.lock:
            self.messages[topic] = (stamp, message)

    def before(self, topic: str, t_ns: int) -> dict | None:
        """The latest message stamped strictly before ``t_ns``, else None (a real-time reader
        only ever holds what has arrived, so the latest one is it)."""
        with self.lock:
            held = self.messages.get(topic)
        return held[1] if held is not None and held[0] < t_ns else None


def stamp(t_ns: int) -> dict:
    return {"sec": t_ns // NS, "nsec": t_ns % NS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connect", required=True, help="the stack's router endpoint")
    parser.add_argument("--vehicle", default="sirene")
    parser.add_argument("--name", default="controller", help="the node whose place it takes")
    parser.add_argument("--lease-ms", type=int, default=1000, help="the stack's zenoh.lease_ms")
    parser.add_argument("--bad-every", type=int, default=0)
    args = parser.parse_args()
    root = f"hil/{args.vehicle}"

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/link/tx/lease", str(args.lease_ms))
    conf.insert_json5("transport/link/tx/keep_alive", "4")
    deadline = time.monotonic() + 30.0
    while True:  # the router may not listen yet: retry, as a node does, for a while
        try:
            session = zenoh.open(conf)
            break
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)

    latest = Latest()
    subs = [
        session.declare_subscriber(f"{root}/{t}", lambda s, t=t: latest.keep(t, s))
        for t in ("nav/state", "mission/target")
    ]
    stop = threading.Event()
    subs.append(session.declare_subscriber(f"{root}/@clock/stop", lambda s: stop.set()))

    def publisher(topic: str) -> zenoh.Publisher:
        return session.declare_publisher(
            f"{root}/{topic}",
            encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE,
        )

    pubs = {t: publisher(t) for t in ("thrusters/cmd", "control/debug", f"stats/{args.name}")}
    seqs = dict.fromkeys(pubs, 0)

    def put(topic: str, t_ns: int, payload: dict) -> None:
        seq = seqs[topic]
        seqs[topic] = seq + 1
        body = {"stamp": stamp(t_ns), "seq": seq, **payload}
        pubs[topic].put(json.dumps(body), attachment=struct.pack("<QQQ", t_ns, seq, t_ns))

    token = session.liveliness().declare_token(f"{root}/@node/{args.name}")
    info: dict = {}
    while not info.get("started") and not stop.is_set():
        for reply in session.get(f"{root}/@clock/info", timeout=1.0):
            if reply.ok is not None:
                info = json.loads(reply.ok.payload.to_bytes())
        time.sleep(0.05)
    epoch, epoch_wall, warp = info["epoch_ns"], info["epoch_wall_ns"], float(info["warp"])
    period = NS // RATE_HZ
    k = max(0, math.ceil((time.time_ns() - epoch_wall) * warp / period))
    steps = bad = 0
    while not stop.is_set():
        deadline = epoch_wall + k * period / warp
        delay = (deadline - time.time_ns()) / NS
        if delay > 0 and stop.wait(delay):
            break
        t_ns = epoch + k * period
        nav, target = latest.before("nav/state", t_ns), latest.before("mission/target", t_ns)
        tau_u, tau_r, failsafe = law(nav, target)
        left, right = allocate(tau_u, tau_r)
        command = {
            "tau_u": left + right,
            "tau_r": ARM * (right - left),
            "thrust": [left, right],
            "failsafe": failsafe,
        }
        steps += 1
        put("thrusters/cmd", t_ns, command)
        if args.bad_every and steps % args.bad_every == 0:
            bad += 1  # breaks auv.ThrusterCmd twice over: a string, and thrust beyond 1e6 N
            put("thrusters/cmd", t_ns, {**command, "tau_u": "full ahead", "thrust": [1e9, 1e9]})
        mode = "failsafe" if failsafe else target["mode"]
        debug = dict.fromkeys(
            ("e", "beta", "z1", "z2", "alpha1", "alpha2", "alpha1_dot", "alpha2a_dot",
             "x_d", "y_d", "gamma"), 0.0,
        )  # fmt: skip
        put("control/debug", t_ns, {**debug, "theta_hat": [0.0] * 11, "mode": mode})
        if k % RATE_HZ == 0:
            stats = {"node": args.name, "clock": "realtime", "steps": steps}
            put(f"stats/{args.name}", t_ns, {**stats, "rate_hz": 25.0, "overruns": 0, "rejects": 0})
        k += 1
    print(json.dumps({"steps": steps, "bad": bad}), flush=True)
    token.undeclare()
    del subs
    session.close()


if __name__ == "__main__":
    main()
