"""The policy generated from the graph (runtime/acl.py), as data and as ``hil acl`` prints it."""

from __future__ import annotations

import json

import pytest
from hil_testkit import REPO, run_hil
from test_secure_profile import PROFILE

from runtime import acl
from runtime.config import load


def test_a_process_group_puts_the_outputs_of_its_nodes_and_nothing_else():
    stack = load(PROFILE)
    groups = {"emulation": ["vehicle", "thrusters", "sensors"], "control": ["controller"]}
    policy = acl.policy(stack, groups)
    emulation = acl.allowed_puts(policy, "emulation")
    for node in groups["emulation"]:
        for topic in stack.nodes[node].outputs:
            assert acl.may_put(emulation, f"hil/sirene/{topic}"), topic
        assert not acl.may_put(emulation, f"hil/sirene/@clock/ack/{node}")
    for plumbing in ("progress", "ack", "request"):  # the process's own, not its nodes'
        assert acl.may_put(emulation, f"hil/sirene/@clock/{plumbing}/emulation")
        assert not acl.may_put(emulation, f"hil/sirene/@clock/{plumbing}/control")
    assert not acl.may_put(emulation, "hil/sirene/thrusters/cmd")
    assert not acl.may_put(emulation, "hil/sirene/nav/state")
    assert (
        acl.allowed_puts(policy, "vehicle") == []
    )  # a node inside a group has no login of its own
    assert acl.allowed_puts(policy, "controller") == []
    with pytest.raises(ValueError, match=r"processes\.control: no node 'pilot'"):
        acl.policy(stack, {"control": ["pilot"]})


def test_the_operator_owns_the_inputs_no_node_publishes():
    stack = load(REPO / "configs" / "hil_serial.yaml")  # thrusters on a bridge: arm, e-stop
    assert "safety/arm" in stack.nodes["thrusters"].inputs
    operator = acl.allowed_puts(acl.policy(stack), "operator")
    assert operator == ["hil/sirene/safety/arm", "hil/sirene/safety/estop"]


def test_hil_acl_prints_the_policy_a_run_would_use(tmp_path):
    shown = run_hil("acl", str(PROFILE), cwd=tmp_path)
    assert shown.returncode == 0, shown.stderr
    assert "generated from the graph" in shown.stdout
    # the visualizer runs in the supervisor's process, which logs in and owns its outputs
    block = shown.stdout.split("supervisor   allow ingress put\n", 1)[1]
    block = block.split("\nsupervisor   allow", 1)[0]
    assert "hil/sirene/viz/scene" in block and "hil/sirene/mission/target" in block
    assert "nav/state" not in block and "visualizer   allow" not in shown.stdout
    as_json = run_hil("acl", str(PROFILE), "--json", cwd=tmp_path)
    policy = json.loads(as_json.stdout.split("\n", 1)[1])
    assert policy == acl.policy(load(PROFILE))
    open_stack = run_hil("acl", "waypoints", cwd=tmp_path)
    assert open_stack.returncode == 0 and "no access control" in open_stack.stdout


def test_a_satellites_router_keeps_the_rules_and_tells_the_primarys_link_by_protocol():
    stack = load(PROFILE, {"zenoh.credentials": "secrets/credentials"})
    policy, warnings = acl.for_satellite(stack, ["tls/10.0.0.1:7447"], ["tcp/127.0.0.1:7448"])
    assert warnings == [] and policy is not None
    assert acl.allowed_puts(policy, "navigation") == acl.allowed_puts(
        acl.policy(stack), "navigation"
    )
    assert not acl.may_put(acl.allowed_puts(policy, "sensors"), "hil/sirene/thrusters/cmd")
    primary = [s for s in policy["subjects"] if s["id"] == "primary"]
    assert primary == [{"id": "primary", "link_protocols": ["tls"]}]
    assert "link_protocols:tls allow ingress put" in acl.describe(policy)

    shared, warnings = acl.for_satellite(stack, ["tcp/10.0.0.1:7447"], ["tcp/127.0.0.1:7448"])
    assert shared is None
    assert any("cannot tell the primary's messages from a local session's" in w for w in warnings)
    assert acl.for_satellite(load(REPO / "configs" / "waypoints.yaml"), ["tls/h:1"], []) == (
        None,
        [],
    )


def test_hil_acl_prints_what_a_satellites_router_would_enforce(tmp_path):
    up = ["--connect", "tls/10.0.0.1:7447"]
    as_json = run_hil("acl", str(PROFILE), *up, "--json", cwd=tmp_path)
    assert as_json.returncode == 0, as_json.stderr
    assert "a satellite's router (linked to tls/10.0.0.1:7447" in as_json.stdout
    shown = json.loads(as_json.stdout.split("\n", 1)[1])
    assert shown == acl.for_satellite(load(PROFILE), up[1:], ["tcp/127.0.0.1:0"])[0]
    shared = run_hil("acl", str(PROFILE), "--connect", "tcp/10.0.0.1:7447", cwd=tmp_path)
    assert shared.returncode == 0 and "enforces no access control" in shared.stdout
    assert "both use tcp" in shared.stderr
