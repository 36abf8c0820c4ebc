"""Health of a run's nodes: liveliness tokens and process exits, judged by each node's
``on_failure`` policy, published on ``health/nodes``.

A death (process exit, or token gone) follows ``nodes.<name>.on_failure``: ``restart: 0`` (the
default) ends the run; ``restart: N`` restarts a node of this orchestrator up to N times, after
``backoff`` seconds, ``factor`` times longer each time (at most ``backoff_max``). A process hosts
one or more nodes: when it dies every one of its nodes is judged, and a restart starts the whole
process again. A node of another host (``--only`` on both sides) cannot be restarted from here:
with ``restart: N`` its loss is tolerated N times and it is "back" when its token returns.
Lockstep restarts nothing (a step cannot happen without the dead node's progress).
"""

from __future__ import annotations

import logging
import queue
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from runtime import keys
from runtime.recorder import RECORDER
from runtime.status import StatusBoard

log = logging.getLogger("hil.up")

HEALTH_PERIOD_S = 0.2
"""Real time: ``health/nodes`` is published this often [s of wall time], and at every change."""


@dataclass
class NodeHealth:
    """What the orchestrator knows of one node: state, counters and its ``on_failure`` policy."""

    name: str
    local: bool
    restart: int = 0
    backoff: float = 1.0
    factor: float = 2.0
    backoff_max: float = 30.0
    state: str = "starting"
    alive: bool = False
    deaths: int = 0
    restarts: int = 0
    since: float = 0.0
    reason: str = ""
    restart_at: float | None = None
    """Monotonic time [s] at which a dead local node is started again."""

    @classmethod
    def of(cls, name: str, section: dict, local: bool) -> NodeHealth:
        policy = section.get("on_failure") or {}
        return cls(
            name,
            local,
            restart=int(policy.get("restart", 0)),
            backoff=float(policy.get("backoff", 1.0)),
            factor=float(policy.get("factor", 2.0)),
            backoff_max=float(policy.get("backoff_max", 30.0)),
        )

    @property
    def policy(self) -> str:
        if not self.restart:
            return "abort"
        return f"restart {self.restart}, backoff {self.backoff:g} s x {self.factor:g}"

    def delay(self) -> float:
        """Back-off before the next restart [s]."""
        return min(self.backoff * self.factor**self.restarts, self.backoff_max)

    def entry(self) -> dict:
        """This node's entry in ``health/nodes``."""
        return {
            "name": self.name,
            "state": self.state,
            "alive": self.alive,
            "local": self.local,
            "deaths": self.deaths,
            "restarts": self.restarts,
            "policy": self.policy,
            "since": self.since,
            "reason": self.reason[:200],
        }


class Health:
    """Every node's health, fed by liveliness tokens (transport thread) and process exits."""

    def __init__(
        self,
        nodes: dict[str, NodeHealth],
        *,
        mode: str,
        satellite: bool,
        processes: dict[str, list[str]],
        expected: set[str],
        children: dict[str, Any],
        respawn: Callable[[str], None],
        run_time: Callable[[], float],
        status: StatusBoard,
    ) -> None:
        self.nodes = nodes
        self.mode = mode
        self.satellite = satellite
        self.processes = processes
        self.process_of = {n: name for name, members in processes.items() for n in members}
        self.expected = expected
        self.children = children
        """Process name -> its ``Child`` (shared with the orchestrator, which starts them)."""
        self.respawn = respawn
        self.run_time = run_time
        self.status = status
        self.alive: set[str] = set()
        self.deaths: list[tuple[str, float]] = []
        self.tokens: queue.SimpleQueue = queue.SimpleQueue()
        self.sink: Callable[[dict], bool] | None = None
        """Publishes one ``health/nodes`` payload (True when it did); None: not published."""
        self.next_publish = 0.0
        self.recording: dict | None = None
        """The recorder's entry in ``health/nodes`` once its recording is in trouble."""

    def recording_news(self, news: dict) -> None:
        """The recorder's word on its recording (failed, degraded, alive again): log it on
        stderr (not on the disk that failed), show it on the status line, publish it."""
        state, reason, t = news["state"], str(news.get("reason", "")), float(news.get("t", 0))
        line = f"recording {'stopped' if state == 'failed' else state} at t = {t:.1f} s: {reason}"
        if state == "alive":
            log.warning("%s (%s)", line, news.get("path", ""))
            self.status.notes.pop(RECORDER, None)
        else:
            log.error("%s (%s)", line, news.get("path", ""))
            self.status.notes[RECORDER] = line.upper() if state == "failed" else line
        self.recording = {
            "name": RECORDER,
            "state": state,
            "alive": True,
            "local": True,
            "deaths": 0,
            "restarts": 0,
            "policy": "record",
            "since": t,
            "reason": reason[:200],
        }
        self.publish(state if state != "alive" else "back", RECORDER, reason)

    def on_token(self, sample: zenoh.Sample) -> None:
        """Liveliness callback (transport thread): queue the change for ``check``."""
        name = keys.node_of_token(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.PUT:
            self.alive.add(name)
            self.status.set_state(name, "alive")
            self.tokens.put((name, True))
        else:
            self.alive.discard(name)
            self.deaths.append((name, time.monotonic()))
            self.status.set_state(name, "DEAD")
            self.tokens.put((name, False))

    def exited(self) -> list[Any]:
        return [c for c in self.children.values() if c.process.poll() is not None]

    def check(self) -> str | None:
        """Follow every death with its node's policy; a reason to abort, or None."""
        now = time.monotonic()
        first: str | None = None  # every death so far is judged (each node of a dead process)
        while True:
            try:
                name, up = self.tokens.get_nowait()
            except queue.Empty:
                break
            reason = self.token(name, up)
            first = first or reason
        for child in self.exited():
            if child.name not in self.processes:  # the recorder
                return first or f"{child.name} exited with code {child.process.returncode}"
            for name in self.processes[child.name]:
                h = self.nodes[name]
                if h.state in ("dead", "failed"):
                    continue
                if self.satellite and child.process.returncode == 0:
                    h.state, h.reason = "dead", "stopped by the primary"
                    continue
                reason = self.died(h, f"exited with code {child.process.returncode}")
                first = first or reason
        if first is not None:
            return first
        for h in self.nodes.values():
            if h.restart_at is not None and now >= h.restart_at:
                h.restart_at = None
                h.restarts += 1
                self.set(h, "restarting", f"restart {h.restarts} of {h.restart}", "restarting")
                process = self.process_of[h.name]
                child = self.children.get(process)
                if child is None or child.process.poll() is not None:
                    log.warning("restarting %s (%d of %d)", process, h.restarts, h.restart)
                    self.respawn(process)
        return None

    def token(self, name: str, up: bool) -> str | None:
        h = self.nodes.get(name)
        if h is None:
            if not up and name == RECORDER and RECORDER in self.expected:
                return f"{name} lost (liveliness token gone)"
            return None
        h.alive = up
        if up:
            if h.state in ("dead", "restarting"):
                log.warning("%s is back (%s)", name, h.reason)
                self.set(h, "alive", f"back after {h.deaths} death(s)", event="back")
            elif h.state == "starting":
                self.set(h, "alive", "ready", event="")
            return None
        if h.state != "alive":
            return None  # already handled (its process exited first)
        child = self.children.get(self.process_of.get(name, name))
        if child is not None and child.process.poll() is not None:
            return self.died(h, f"exited with code {child.process.returncode}")
        return self.died(h, "lost (liveliness token gone)")

    def died(self, h: NodeHealth, reason: str) -> str | None:
        """Log a death and restart, tolerate or give up by the policy; a reason to abort."""
        h.deaths += 1
        h.alive = False
        t = self.run_time()
        log.error("%s died at t = %.3f s: %s (policy: %s)", h.name, t, reason, h.policy)
        if not h.restart:
            self.set(h, "failed", reason, event="failed")
            return f"{h.name} {reason}"
        if self.mode == "lockstep":
            self.set(h, "failed", reason, event="failed")
            return f"{h.name} {reason} (lockstep cannot restart a node: the tick needs it)"
        if h.local:
            if h.restarts >= h.restart:
                self.set(h, "failed", reason, event="failed")
                return f"{h.name} {reason}; gave up after {h.restarts} restart(s)"
            child = self.children.get(self.process_of[h.name])
            if child is not None and child.process.poll() is None:
                child.process.kill()  # its token is gone but it runs: hung or cut off
                child.process.wait()
            h.restart_at = time.monotonic() + h.delay()
            log.warning("%s: restart %d of %d in %.2f s", h.name, h.restarts + 1, h.restart,
                        h.delay())  # fmt: skip
        elif h.deaths > h.restart:
            self.set(h, "failed", reason, event="failed")
            return f"{h.name} {reason}; lost more than {h.restart} time(s)"
        self.set(h, "dead", reason, event="died" if h.local else "lost")
        return None

    def set(self, h: NodeHealth, state: str, reason: str, event: str | None = None) -> None:
        h.state, h.reason, h.since = state, reason, self.run_time()
        self.status.set_state(h.name, state if state != "failed" else "DEAD")
        if event is not None:
            self.publish(event, h.name, reason)

    def publish(self, event: str = "", node: str = "", reason: str = "") -> None:
        """``health/nodes`` (real time only), stamped with the run time."""
        if self.sink is None or self.mode == "lockstep":
            return
        payload = {
            "nodes": [h.entry() for h in self.nodes.values()]
            + ([self.recording] if self.recording else []),
            "event": event,
            "node": node,
            "reason": reason[:200],
        }
        if self.sink(payload):
            self.next_publish = time.monotonic() + HEALTH_PERIOD_S
