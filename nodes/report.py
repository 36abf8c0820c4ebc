"""Mission figures of a run, read back from its MCAP file (never from in-memory state).

Balls are judged on the true position (``truth/state``), in order, as the paper's problem
statement defines them; the supervisor's own view (from the navigation estimate) is reported
next to it.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from itertools import pairwise
from pathlib import Path
from typing import Any

import msgspec
from mcap.exceptions import McapError

from nodes.common import current, wrap
from runtime.codec import Registry, Reject
from runtime.mcap_log import read_messages

NS = 1_000_000_000
TOPICS = ("truth/state", "nav/current", "mission/status", "thrusters/state")


def read_topics(
    path: Path, topics: tuple[str, ...] = TOPICS, left_out: Counter | None = None
) -> dict[str, list[dict]]:
    """Decoded messages of ``topics``, each topic in the order it was recorded (its log order);
    a file cut short yields what it holds. A message that fails the schema its channel names (a
    tool's or an intruder's garbage, which the recorder keeps as it came) is left out, counted
    per topic in ``left_out``."""
    out: dict[str, list[dict]] = {t: [] for t in topics}
    registry = Registry()
    decoders = {}
    plain = msgspec.json.Decoder().decode
    try:
        for message in read_messages(path, topics):
            decode = decoders.get(message.type)
            if decode is None:
                known = message.type in registry.types
                decode = decoders[message.type] = registry.decoder(message.type) if known else plain
            try:
                value = decode(message.data)
            except msgspec.DecodeError:
                value = Reject("malformed", "")
            if isinstance(value, Reject) or not isinstance(value, dict):
                if left_out is not None:
                    left_out[message.topic] += 1
                continue
            out[message.topic].append(value)
    except (McapError, EOFError, ValueError):
        pass  # a file cut short by a crash: keep what was read
    return out


def _t(message: dict, epoch: int) -> float:
    return (message["stamp"]["sec"] * NS + message["stamp"]["nsec"] - epoch) / NS


def mission_figures(stack: Mapping[str, Any], path: Path) -> dict[str, Any]:
    """The mission criteria of one run: balls in order and when, final distance and heading,
    u_r against Vc, V^c against Vc, saturation time and failsafe events."""
    supervisor = next(
        (s for n, s in stack["nodes"].items() if s.get("type", n) == "supervisor"), None
    )
    if supervisor is None:
        return {}
    left_out: Counter = Counter()
    data = read_topics(Path(path), left_out=left_out)
    truth = data["truth/state"]
    if not truth:
        return {"error": "no truth/state in the log"}
    epoch = truth[0]["stamp"]["sec"] * NS + truth[0]["stamp"]["nsec"]
    points = [tuple(p) for p in supervisor["waypoints"]]
    radii = list(supervisor.get("epsilon") or [])
    V_c, phi_c, _, _ = current(stack)
    reached: list[float] = []
    for m in truth:
        i = len(reached)
        if i >= len(points) - 1:
            break
        if math.hypot(m["x"] - points[i][0], m["y"] - points[i][1]) <= radii[i]:
            reached.append(_t(m, epoch))
    last = truth[-1]
    t_end = _t(last, epoch)
    goal = points[-1]
    tail = [m for m in truth if _t(m, epoch) >= t_end - 100.0]
    figures: dict[str, Any] = {
        "t_end": t_end,
        "balls_total": len(points) - 1,
        "balls_reached": len(reached),
        "balls_in_order": len(reached) == len(points) - 1,
        "ball_times": reached,
        "final_distance": math.hypot(last["x"] - goal[0], last["y"] - goal[1]),
        "mean_distance_last100": sum(math.hypot(m["x"] - goal[0], m["y"] - goal[1]) for m in tail)
        / len(tail),
        "u_r_final": last["u_r"],
        "V_c": V_c,
        "phi_c": phi_c,
        "heading_error_deg": math.degrees(wrap(last["psi"] - phi_c - math.pi)) if V_c > 0 else None,
    }
    cur = data["nav/current"]
    if cur:
        figures["V_c_hat_final"] = cur[-1]["V_c"]
        figures["V_c_hat_error_pct"] = (100.0 * (cur[-1]["V_c"] - V_c) / V_c) if V_c > 0 else None
    thr = data["thrusters/state"]
    if thr and len(thr) > 1:
        period = _t(thr[1], epoch) - _t(thr[0], epoch)
        figures["saturation_time_s"] = period * sum(any(m["saturated"]) for m in thr)
        figures["watchdog_time_s"] = period * sum(m["watchdog"] for m in thr)
    status = data["mission/status"]
    if status:
        figures["mission_state"] = status[-1]["state"]
        figures["mission_reason"] = status[-1]["reason"]
        figures["failsafe_events"] = sum(
            1 for a, b in pairwise(status) if b["state"] == "failsafe" and a["state"] != "failsafe"
        )
        figures["supervisor_reached"] = status[-1]["reached"]
    if left_out:
        figures["left_out"] = dict(sorted(left_out.items()))
    return figures


def summary_lines(figures: Mapping[str, Any]) -> list[str]:
    """The end-of-run summary of ``hil up`` and ``hil sim``."""
    if not figures:
        return []
    if "error" in figures:
        return [f"mission: {figures['error']}"]
    out = []
    if figures["balls_total"]:
        times = ", ".join(f"{t:.0f}" for t in figures["ball_times"])
        out.append(
            f"balls reached in order: {figures['balls_reached']}/{figures['balls_total']}"
            f" at t = [{times}] s"
        )
    out.append(
        f"final distance to the last point: {figures['final_distance']:.3f} m "
        f"(mean over the last 100 s: {figures['mean_distance_last100']:.3f} m)"
    )
    if figures["heading_error_deg"] is not None:
        out.append(
            f"final heading - (phi_c + pi): {figures['heading_error_deg']:+.2f} deg; "
            f"u_r = {figures['u_r_final']:.3f} m/s against Vc = {figures['V_c']:.3f} m/s"
        )
    if "V_c_hat_final" in figures:
        err = figures["V_c_hat_error_pct"]
        out.append(
            f"V^c = {figures['V_c_hat_final']:.4f} m/s against Vc = {figures['V_c']:.4f} m/s"
            + (f" ({err:+.2f} %)" if err is not None else "")
        )
    if "mission_state" in figures:
        out.append(
            f"mission: {figures['mission_state']} ({figures['mission_reason']}); "
            f"failsafe events {figures['failsafe_events']}, "
            f"saturated {figures.get('saturation_time_s', 0.0):.1f} s"
        )
    if "left_out" in figures:
        counts = ", ".join(f"{topic} {n}" for topic, n in figures["left_out"].items())
        out.append(f"left out of these figures, failing their schema: {counts}")
    return out
