"""Property: every AUV node survives any payload on any input (configs/waypoints_current.yaml,
with the thrusters' safety inputs on so that safety/arm and safety/estop are fuzzed too).

Hypothesis feeds each input topic of each node with valid, arbitrary, mistyped, huge, NaN/inf,
truncated, oversized and random payloads through ``Binding.receive`` (the other inputs get
valid messages drawn from their schemas, extremes included, so the control laws really run),
and steps the node. It steps every tick, counts exactly the bad payloads (as judged by an
independent oracle), logs them with key and reason, publishes only finite, schema-valid
messages, and the controller publishes a finite thrusters/cmd at every step.

(Named apart from tests/runtime/test_bad_input_props.py: test folders are not packages here,
so two test modules may not share a file name.)
"""

from __future__ import annotations

import json

import pytest
from bad_input_kit import EXAMPLES, check_example, drive, inputs_of, report_examples
from hil_testkit import REPO
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from runtime.binding import Binding
from runtime.codec import Registry, Reject
from runtime.config import load

STACK = load(REPO / "configs" / "waypoints_current.yaml", {"nodes.thrusters.safety_inputs": True})
REGISTRY = Registry(STACK.schema_dirs())
STEPS = 5
SETTINGS = settings(
    max_examples=50,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@pytest.fixture(scope="module", autouse=True)
def examples_summary(request):
    yield
    report_examples(request.config, "auv/")


def test_every_auv_input_is_covered():
    topics = {topic for _, topic in inputs_of(STACK)}
    assert {"thrusters/cmd", "nav/state", "mission/target", "safety/estop"} <= topics
    assert {name for name, _ in inputs_of(STACK)} == set(STACK.nodes)


@pytest.mark.parametrize(("name", "topic"), inputs_of(STACK))
def test_auv_node_survives_hostile_input(name, topic):
    @SETTINGS
    @given(st.data())
    def hostile(data):
        EXAMPLES[f"auv/{name}/{topic}"] += 1
        outcome = drive(STACK, REGISTRY, name, topic, data.draw, STEPS)
        check_example(REGISTRY, STACK, name, topic, outcome, STEPS)
        if name == "controller":
            commands = [d for t, d in outcome.outputs if t == "thrusters/cmd"]
            assert len(commands) == STEPS  # a command every step, failsafe zero at worst

    hostile()


EDGE_NAV = {"x": 0.0, "y": 0.0, "psi": 0.0, "u_r": -100.0, "v_r": -100.0, "r": -100.0}
"""A schema-valid navigation state on the edge of its range (what the property tests draw)."""


def test_the_controller_keeps_its_commands_within_the_wire_range():
    """At schema-edge inputs the law asks for ~3e7 N; the command must still be deliverable."""
    binding = Binding(STACK.build("controller"), REGISTRY, epoch_ns=0, clock="lockstep")
    current = dict.fromkeys(
        ("vcx", "vcy", "V_c", "phi_c", "vcx_dot", "vcy_dot", "V_c_dot", "phi_c_dot"), 0.0
    )
    current.update(x_tilde=0.0, y_tilde=0.0)
    target = {"sigma": 0, "n": 1, "p_sigma": [25.0, 0.0], "epsilon": 5.0, "mode": "transit",
              "U_d": 0.5}  # fmt: skip
    commands = []
    for k in range(1, 4):
        t = k * binding.period_ns
        stamp = {"sec": 0, "nsec": t - binding.period_ns // 2}
        for topic, body in (("nav/state", EDGE_NAV), ("nav/current", current),
                            ("mission/target", target)):  # fmt: skip
            assert binding.receive(topic, json.dumps({"stamp": stamp, "seq": k, **body}).encode())
        commands += [data for topic, data, _ in binding.step(t) if topic == "thrusters/cmd"]
    assert len(commands) == 3
    for data in commands:
        assert not isinstance(REGISTRY.decode("auv.ThrusterCmd", data), Reject), data
