"""Partitions across hosts: two network namespaces joined by a veth pair, one ``hil up --only``
in each, the link cut mid-run and (in the first test) restored.

Namespace A holds the primary (vehicle, thrusters, sensors, the clock, the router and the
recorder); namespace B the satellite (navigation, controller, supervisor) with its own router
and its own MCAP. The link is cut with ``ip link set <veth> down`` in B. Both MCAPs are judged
afterwards; the figures (cut to zero thrust, cut to failsafe, restore to resumed) are printed.
Real time only: lockstep across a cut link stalls by design (see docs/partitions.md).
"""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest
from hil_testkit import REPO, assert_topics_hold_their_types, hil_argv, read_mcap
from netns_kit import Pair

from runtime import transport
from runtime.executors import EXIT_OK, EXIT_RUNTIME

PORT = 7447
PRIMARY_NODES = "vehicle,thrusters,sensors"
SATELLITE_NODES = "navigation,controller,supervisor"
ZERO_THRUST_WITHIN_S = 0.5
"""Cut -> zero thrust with the watchdog flag at thrusters/state: the watchdog is 3 controller
periods (0.12 s) after the last command that crossed, plus a thrusters period and scheduling
on a loaded 2-core machine."""
RESUME_WITHIN_S = 4.0
"""Restore -> thrust again: the satellite's router re-dials at most every second
(``transport.ROUTER_RETRY``), then the first command crosses."""
LEASE_S = 1.0
"""``zenoh.lease_ms``: a cut link is declared dead (tokens gone) about this long after."""
FAILSAFE_WITHIN_S = 2.0
"""Cut -> the satellite's supervisor in failsafe: navigation stops once its inputs are older
than its ``stale`` (0.5 s), then nav/state goes stale for the supervisor (0.5 s)."""


def test_a_router_redials_for_ever_a_client_gives_up():
    section = {"listen": ["tcp/127.0.0.1:7447"]}
    primary = ["tcp/10.0.0.1:7447"]
    linked = transport.session_config(section, "router", ["tcp/127.0.0.1:0"], primary)["connect"]
    assert linked["endpoints"] == primary
    assert linked["timeout_ms"] == -1 and linked["exit_on_failure"] is False
    assert linked["retry"]["period_max_ms"] <= 1000  # a healed link rejoins within a second
    client = transport.session_config(section, "client", connect=primary)["connect"]
    assert client["timeout_ms"] == 10000 and client["exit_on_failure"] is True


class NsHil:
    """``hil ARGS`` run inside a network namespace, its output in a file."""

    def __init__(self, ns: str, name: str, *args: str, cwd: Path) -> None:
        self.out_path = cwd / f"{name}.out"
        with open(self.out_path, "wb") as out:
            self.popen = subprocess.Popen(
                ["ip", "netns", "exec", ns, *hil_argv(), *args],
                cwd=cwd,
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
            )

    def text(self) -> str:
        return self.out_path.read_text(errors="replace")

    def kill(self) -> None:
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.wait(10)


def stack_file(tmp_path: Path, duration: float) -> Path:
    """The way-point scenario in real time, remote-node losses tolerated, no visualizer."""
    tolerate = {"on_failure": {"restart": 5}}
    config = {
        "extends": str(REPO / "configs" / "waypoints_current.yaml"),
        "clock": {"mode": "realtime", "duration": duration},
        "nodes": {
            "thrusters": {"time_constant": 0},
            "navigation": tolerate,
            "controller": tolerate,
            "supervisor": tolerate,
            "visualizer": {"enabled": False},
        },
    }
    path = tmp_path / "partition.yaml"
    path.write_text(json.dumps(config))  # JSON is YAML
    return path


def start(pair: Pair, tmp_path: Path, duration: float) -> tuple[NsHil, NsHil, Path, Path]:
    """The primary in A, the satellite in B; returns once mission/status crosses to A."""
    config = str(stack_file(tmp_path, duration))
    endpoint = f"tcp/{pair.addr_a}:{PORT}"
    primary_mcap, satellite_mcap = tmp_path / "primary.mcap", tmp_path / "satellite.mcap"
    primary = NsHil(
        pair.a, "primary", "up", config, "--only", PRIMARY_NODES, "--listen", endpoint,
        "--record", str(primary_mcap), cwd=tmp_path,
    )  # fmt: skip
    time.sleep(1.0)
    satellite = NsHil(
        pair.b, "satellite", "up", config, "--only", SATELLITE_NODES, "--connect", endpoint,
        "--record", str(satellite_mcap), cwd=tmp_path,
    )  # fmt: skip
    probe = subprocess.run(
        ["ip", "netns", "exec", pair.a, *hil_argv(), "echo", "mission/status",
         "--connect", endpoint, "--count", "1", "--timeout", "60"],
        capture_output=True, text=True, timeout=90, cwd=tmp_path,
    )  # fmt: skip
    assert '"state"' in probe.stdout, (probe.stdout, probe.stderr, primary.text(), satellite.text())
    return primary, satellite, primary_mcap, satellite_mcap


def run_time(message: dict, epoch: int) -> float:
    """A message's stamp as run time [s]."""
    return (message["stamp"]["sec"] * 1_000_000_000 + message["stamp"]["nsec"] - epoch) / 1e9


def received(recording, topic: str, epoch: int) -> list[float]:
    """Receive times [s of run time] of a topic's messages in one host's file."""
    return [(m.log_time - epoch) / 1e9 for m in recording.messages[topic]]


def zeroed(state: dict) -> bool:
    """A thrusters/state of zero thrust set by the watchdog."""
    return state["thrust"] == [0.0, 0.0] and state["watchdog"]


@pytest.mark.slow
@pytest.mark.cores(0.5)
def test_cut_link_failsafe_then_resume(pair, tmp_path):
    primary, satellite, primary_mcap, satellite_mcap = start(pair, tmp_path, duration=30)
    try:
        time.sleep(10.0)  # the stack runs: the cut falls at about t = 10 s
        cut_ns = time.time_ns()
        pair.cut()
        time.sleep(5.0)
        restore_ns = time.time_ns()
        pair.restore()
        t0 = time.monotonic()
        primary_code = primary.popen.wait(timeout=60)
        satellite_code = satellite.popen.wait(timeout=30)
        exit_after_s = time.monotonic() - t0
    finally:
        primary.kill()
        satellite.kill()
    logs = f"--- primary\n{primary.text()}\n--- satellite\n{satellite.text()}"
    assert primary_code == EXIT_OK, logs
    assert satellite_code == EXIT_OK, logs
    print(f"\nboth hil up exited {exit_after_s:.1f} s after the restore (run ends at t = 30 s)")

    prim = read_mcap(primary_mcap)
    sat = read_mcap(satellite_mcap)
    for recording in (prim, sat):
        assert_topics_hold_their_types(recording)
    epoch = int(prim.metadata["run"]["epoch_ns"])
    assert int(sat.metadata["run"]["epoch_ns"]) == epoch  # one run, one clock
    t_cut, t_restore = (cut_ns - epoch) / 1e9, (restore_ns - epoch) / 1e9
    assert 5.0 < t_cut < 15.0, t_cut

    # Vehicle side: the watchdog zeroes thrust; the simulator keeps its own rate meanwhile.
    states = [(run_time(m, epoch), m) for m in prim.decoded("thrusters/state")]
    before = [m for t, m in states if t_cut - 1.0 < t < t_cut]
    assert any(m["thrust"] != [0.0, 0.0] for m in before), "no thrust before the cut"
    # zero from here to the restore (a loaded machine can trip the watchdog for a step earlier)
    thrusting = [t for t, m in states if t_cut - 1.0 < t < t_restore and not zeroed(m)]
    t_zero = next(t for t, m in states if t > max(thrusting, default=t_cut) and t > t_cut)
    during = [m for t, m in states if t_zero <= t < t_restore]
    assert all(zeroed(m) for m in during)
    assert len(during) >= 0.8 * 50 * (t_restore - t_zero), "the vehicle side lost its rate"
    t_thrust = next(t for t, m in states if t > t_restore and m["thrust"] != [0.0, 0.0])

    # What the primary said: the remote nodes lost (tolerated by on_failure) and back.
    health = [(run_time(m, epoch), m) for m in prim.decoded("health/nodes")]
    events = {(m["node"], m["event"]) for t, m in health if m["event"]}
    for name in SATELLITE_NODES.split(","):
        lost = next(t for t, m in health if m["node"] == name and m["event"] == "lost")
        back = next(t for t, m in health if m["node"] == name and m["event"] == "back")
        assert t_cut < lost < t_cut + LEASE_S + 2.0, (name, lost, t_cut)
        assert t_restore < back < t_restore + RESUME_WITHIN_S, (name, back, t_restore)
    assert not any(event == "failed" for _, event in events), events
    last = health[-1][1]
    for entry in last["nodes"]:
        if entry["name"] in SATELLITE_NODES.split(","):
            assert entry["alive"] and entry["deaths"] == 1 and entry["restarts"] == 0, entry

    # Satellite side: its local traffic goes on, its inputs from the vehicle side show the gap.
    sensed = received(sat, "sensors/position", epoch)
    gap = [t for t in sensed if t_cut + LEASE_S < t < t_restore]
    assert not gap, f"sensors/position crossed a cut link at {gap[:3]}"
    assert any(t > t_restore for t in sensed), "sensors/position never came back"
    statuses = [(run_time(m, epoch), m) for m in sat.decoded("mission/status")]
    kept = [m for t, m in statuses if t_cut < t < t_restore]
    assert len(kept) >= 0.8 * 5 * (t_restore - t_cut), "the satellite lost its local traffic"
    failsafe = next((t for t, m in statuses if t > t_cut and m["state"] == "failsafe"), None)
    assert failsafe is not None, "the satellite's supervisor never went failsafe during the cut"
    assert failsafe - t_cut < FAILSAFE_WITHIN_S, failsafe - t_cut
    final = statuses[-1][1]
    assert final["state"] == "running", final
    assert final["sigma"] >= next(m for t, m in statuses if t < t_cut)["sigma"]

    # The primary's file shows the gap of what only crosses the link.
    crossed = [(run_time(m, epoch), m) for m in prim.decoded("mission/status")]
    assert not [t for t, _ in crossed if t_cut + LEASE_S < t < t_restore]
    t_running = next(t for t, m in crossed if t > t_restore and m["state"] == "running")

    print(
        f"cut at t = {t_cut:.2f} s, restored at t = {t_restore:.2f} s\n"
        f"cut -> zero thrust (watchdog) at thrusters/state: {1e3 * (t_zero - t_cut):.0f} ms\n"
        f"cut -> remote nodes lost on health/nodes: "
        f"{min(t for t, m in health if m['event'] == 'lost') - t_cut:.2f} s\n"
        f"cut -> satellite mission/status failsafe: "
        f"{failsafe - t_cut:.2f} s\n"
        f"restore -> thrust again: {t_thrust - t_restore:.2f} s\n"
        f"restore -> remote nodes back on health/nodes: "
        f"{max(t for t, m in health if m['event'] == 'back') - t_restore:.2f} s\n"
        f"restore -> sensors/position at the satellite: "
        f"{min(t for t in sensed if t > t_restore) - t_restore:.2f} s\n"
        f"restore -> mission/status running at the primary: {t_running - t_restore:.2f} s; "
        f"final {final['state']}, way-point {final['sigma']}"
    )
    assert t_zero - t_cut < ZERO_THRUST_WITHIN_S
    assert t_thrust - t_restore < RESUME_WITHIN_S
    assert t_running - t_restore < RESUME_WITHIN_S


@pytest.mark.slow
@pytest.mark.cores(0.5)
def test_a_link_never_restored_hangs_nothing(pair, tmp_path):
    duration = 12.0
    primary, satellite, primary_mcap, satellite_mcap = start(pair, tmp_path, duration)
    try:
        time.sleep(4.0)
        pair.cut()
        t0 = time.monotonic()
        primary_code = primary.popen.wait(timeout=60)
        satellite_code = satellite.popen.wait(timeout=60)
        satellite_after_s = time.monotonic() - t0
    finally:
        primary.kill()
        satellite.kill()
    logs = f"--- primary\n{primary.text()}\n--- satellite\n{satellite.text()}"
    assert primary_code == EXIT_OK, logs  # the losses are within on_failure: restart 5
    assert satellite_code == EXIT_RUNTIME, logs
    assert "the primary is out of reach" in satellite.text(), logs
    print(f"\nsatellite exited {satellite_after_s:.1f} s after a cut that never healed")
    prim = read_mcap(primary_mcap)
    sat = read_mcap(satellite_mcap)
    for recording in (prim, sat):
        assert_topics_hold_their_types(recording)
    epoch = int(prim.metadata["run"]["epoch_ns"])
    states = [run_time(m, epoch) for m in prim.decoded("thrusters/state")]
    assert max(states) > duration - 0.5  # the vehicle side ran to the end on its own
    statuses = [run_time(m, epoch) for m in sat.decoded("mission/status")]
    assert max(statuses) > duration  # the satellite too, until it gave up on the primary
