"""Process groups (``processes:``): checked at load with the key path of any mistake, unlisted
nodes get a process of their own, the shipped scenarios group the AUV stack by role, and a
node that may end the run must say so (``STOPS``)."""

from __future__ import annotations

import os
import signal
import time

import pytest
from hil_testkit import (
    DEMO,
    REPO,
    LiveHil,
    group_pid,
    listen,
    read_mcap,
    run_hil,
    wait_until_flowing,
)
from mcap.reader import make_reader

from runtime.config import PER_NODE, ConfigError, load, per_node
from runtime.demo import Filter
from runtime.executors import EXIT_RUNTIME
from runtime.node import NodeSpec

PLACE = {"zenoh.listen": ["tcp/127.0.0.1:1"]}


def test_unlisted_nodes_get_a_process_each_in_config_order():
    stack = load(DEMO, {"processes": {"chain": ["filter", "source"]}})
    assert stack.processes() == {"chain": ["source", "filter"], "sink": ["sink"]}
    assert stack.process_of() == {"source": "chain", "filter": "chain", "sink": "sink"}
    per_node(stack)
    assert stack.processes() == {name: [name] for name in ("source", "filter", "sink")}
    assert PER_NODE == "per-node"


@pytest.mark.parametrize(
    ("processes", "words"),
    [
        ({"chain": ["source", "nobody"]}, "processes.chain: no node 'nobody'"),
        ({"a": ["source"], "b": ["source", "sink"]}, "processes.b: source is already hosted by a"),
        ({"chain": "source"}, "processes.chain: expected a list of node names"),
        ({"bad name": ["source"]}, "processes.bad name: process name"),
        ({"recorder": ["source"]}, "processes.recorder: the name 'recorder' is reserved"),
        ({"sink": ["source"]}, "processes.sink: a process may not take the name of node sink"),
        (["source"], "processes: expected an object"),
    ],
)
def test_bad_groups_fail_at_load_with_their_path(processes, words):
    with pytest.raises(ConfigError) as info:
        load(DEMO, {"processes": processes})
    assert words in str(info.value)


def test_disabled_nodes_leave_their_group():
    overrides = {"processes": {"chain": ["source", "filter"]}, "nodes.filter.enabled": False}
    stack = load(DEMO, overrides)
    assert stack.processes() == {"chain": ["source"], "sink": ["sink"]}


@pytest.mark.parametrize(
    ("config", "bridge"),
    [("waypoints_current", None), ("hil_serial", "thrusters"), ("hil_mavlink", "thrusters")],
)
def test_shipped_scenarios_group_by_role(config, bridge):
    stack = load(REPO / "configs" / f"{config}.yaml", PLACE)
    plant = ["vehicle", "sensors"] if bridge else ["vehicle", "thrusters", "sensors"]
    expected = {
        "plant": plant,
        "navigation": ["navigation"],
        "controller": ["controller"],
        "supervisor": ["supervisor", "visualizer"],
    }
    if bridge:
        expected[bridge] = [bridge]
    assert stack.processes() == expected


def test_a_node_that_does_not_declare_stops_may_not_end_the_run():
    node = Filter(NodeSpec("filter", {"rate": 50, "tau": 0.2}))
    with pytest.raises(RuntimeError, match="STOPS = True"):
        node.request_stop(True, "done")


def test_hil_node_needs_a_name_or_a_process(tmp_path):
    done = run_hil("node", "--config", str(DEMO), cwd=tmp_path)
    assert done.returncode == 2 and "give a node name or --process" in done.stderr
    done = run_hil("node", "--process", "nowhere", "--config", str(DEMO), cwd=tmp_path)
    assert done.returncode == 2 and "no process 'nowhere'" in done.stderr


@pytest.mark.slow
@pytest.mark.cores(0.5)
def test_a_killed_group_reports_each_node_and_restarts_as_one(tmp_path, port):
    """SIGKILL of a process hosting two nodes: both die on ``health/nodes``, the process is
    started again once, both are back, and the run ends at its duration."""
    out = tmp_path / "group.mcap"
    up = LiveHil(
        "up", str(DEMO), "--clock", "realtime", "--duration", "12", "--record", str(out),
        "--set", "processes.chain=[source, filter]", "--set", "nodes.sink.stop_after=1000",
        "--set", "nodes.source.on_failure={restart: 1, backoff: 0.2}",
        "--set", "nodes.filter.on_failure={restart: 1, backoff: 0.2}",
        *listen(port), cwd=tmp_path,
    )  # fmt: skip
    try:
        wait_until_flowing(port)
        pid = group_pid(up.popen.pid, "chain")
        assert pid is not None, up.text()
        os.kill(pid, signal.SIGKILL)
        code = up.wait(timeout=60)
    finally:
        up.kill()
    text = up.text()
    assert code == 0, text
    assert text.count("restarting chain") == 1, text
    events = [(m["event"], m["node"]) for m in read_mcap(out).decoded("health/nodes") if m["event"]]
    for node in ("source", "filter"):
        assert ("died", node) in events and ("back", node) in events, events
        assert events.index(("died", node)) < events.index(("back", node))


@pytest.mark.slow
@pytest.mark.timing
@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_a_node_that_dies_before_it_is_ready_fails_the_start_at_once(
    tmp_path, port, node_fixtures, clock
):
    """``hil up`` names the node and its exit code, stops the other nodes at once (they wait
    for a start that will not come) and the recorder closes its file. (The nodes had 5 s each
    to stop by themselves, one after the other, and the recorder, not yet listening when told
    to finish, 15 s: 20 s for the demo's three nodes, 26 s for the way-point stack.)"""
    record = tmp_path / "run.mcap"
    started = time.monotonic()
    done = run_hil(
        "up", str(DEMO), "--clock", clock, "--duration", "30", "--record", str(record),
        "--set", f"nodes.filter.type={node_fixtures}:DiesAtStart", *listen(port), cwd=tmp_path,
    )  # fmt: skip
    took = time.monotonic() - started
    assert done.returncode == EXIT_RUNTIME, done.stdout + done.stderr
    assert "filter exited with code 7 before it was ready" in done.stdout, done.stdout
    assert took < 8.0, f"hil up took {took:.1f} s to give up a start that failed"
    with record.open("rb") as stream:  # closed with its summary: nothing was recorded
        assert make_reader(stream).get_summary().statistics.message_count == 0
