"""Property: the demo nodes survive any payload on any input (runtime/demo.py, configs/demo.yaml).

Hypothesis feeds each input topic of each node with valid, arbitrary, mistyped, huge, NaN/inf,
truncated, oversized and random payloads through ``Binding.receive``, and steps the node: it
steps every tick, counts exactly the bad payloads (as judged by an independent oracle), logs
them once with key and reason, and everything it publishes is finite and schema-valid.
"""

from __future__ import annotations

import pytest
from bad_input_kit import EXAMPLES, check_example, drive, inputs_of, report_examples
from hil_testkit import DEMO
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from runtime.codec import Registry
from runtime.config import load

STACK = load(DEMO)
REGISTRY = Registry(STACK.schema_dirs())
STEPS = 6
SETTINGS = settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@pytest.fixture(scope="module", autouse=True)
def examples_summary(request):
    yield
    report_examples(request.config, "demo/")


def test_every_demo_input_is_covered():
    assert inputs_of(STACK) == [("filter", "signal/raw"), ("sink", "signal/filtered")]


@pytest.mark.parametrize(("name", "topic"), inputs_of(STACK))
def test_demo_node_survives_hostile_input(name, topic):
    @SETTINGS
    @given(st.data())
    def hostile(data):
        EXAMPLES[f"demo/{name}/{topic}"] += 1
        outcome = drive(STACK, REGISTRY, name, topic, data.draw, STEPS)
        check_example(REGISTRY, STACK, name, topic, outcome, STEPS)

    hostile()
