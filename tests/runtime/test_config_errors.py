"""Stack loading (runtime/config.py): every bad config fails at load with the YAML path of the
offending key; ``hil up`` and ``hil sim`` exit 2 on it before starting anything.
"""

from __future__ import annotations

import textwrap
import time
from pathlib import Path

import pytest
from hil_testkit import DEMO, run_hil

from runtime.config import ConfigError, from_dict, load, parse_clock
from runtime.node import period_ns

GOOD = """\
name: unit
seed: 3
clock: {mode: lockstep, duration: 1}
vehicle: {id: unit}
nodes:
  source: {type: "runtime.demo:Source", rate: 50}
  filter:
    type: "runtime.demo:Filter"
    rate: 50
    tau: 0.2
  sink: {type: "runtime.demo:Sink", rate: 10}
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "stack.yaml"
    path.write_text(textwrap.dedent(text))
    return path


def load_error(tmp_path: Path, text: str) -> str:
    with pytest.raises(ConfigError) as info:
        load(write(tmp_path, text))
    return str(info.value)


def test_the_good_stack_loads_with_defaults(tmp_path):
    stack = load(write(tmp_path, GOOD))
    assert list(stack.nodes) == ["source", "filter", "sink"]
    assert stack.config["zenoh"]["listen"] == ["tcp/127.0.0.1:7447"]
    assert stack.config["clock"]["stats_period"] == 1.0
    assert stack.config["nodes"]["source"]["noise"] == 0.1
    assert stack.base_period_ns() == 20_000_000
    assert stack.publisher_of() == {
        "signal/raw": "source",
        "signal/filtered": "filter",
        "signal/summary": "sink",
    }
    assert stack.warnings == []


@pytest.mark.parametrize(
    ("old", "new", "path", "words"),
    [
        ("tau: 0.2", "tau: 0.2\n    taus: 1", "nodes.filter.taus", "unknown key"),
        ("seed: 3", "seed: 3\nsede: 4", "sede", "unknown key"),
        ("duration: 1}", "duration: 1, mod: x}", "clock.mod", "unknown key"),
        ("{id: unit}", "{id: unit, name: x}", "vehicle.name", "unknown key"),
        ("rate: 50}", "rate: -1}", "nodes.source.rate", "got -1"),
        ("tau: 0.2", "tau: 0", "nodes.filter.tau", "expected > 0"),
        ("tau: 0.2", "tau: fast", "nodes.filter.tau", "expected a number"),
        ("seed: 3", "seed: -3", "seed", "expected >= 0"),
        ("seed: 3", "seed: 1.5", "seed", "expected an integer"),
        ("duration: 1}", "duration: 0}", "clock.duration", "expected > 0"),
        ("duration: 1}", "duration: 1, slot: -0.001}", "clock.slot", "expected >= 0"),
        ("mode: lockstep", "mode: warp=0", "clock.mode", "warp=N"),
        ("mode: lockstep", "mode: fast", "clock.mode", "expected lockstep"),
        ('"runtime.demo:Sink"', '"runtime.demo:Nope"', "nodes.sink.type", "not a Node class"),
        ('"runtime.demo:Sink"', "no_such_node_type", "nodes.sink.type", "unknown node type"),
        ('"runtime.demo:Sink"', '"no_such_module:Sink"', "nodes.sink.type", "no_such_module"),
        ('"runtime.demo:Sink"', "7", "nodes.sink.type", "expected a string"),
        ("{id: unit}", "{id: 'a/b'}", "vehicle.id", "use letters"),
        ("rate: 10}", "rate: 3}", "nodes.sink.rate", "no whole-nanosecond period"),
    ],
)
def test_bad_keys_fail_with_their_path(tmp_path, old, new, path, words):
    assert old in GOOD
    message = load_error(tmp_path, GOOD.replace(old, new, 1))
    assert message.startswith(f"{path}:") or f": {path}:" in message, message
    assert words in message, message


def test_a_duplicate_yaml_key_fails_with_its_path_and_line(tmp_path):
    message = load_error(tmp_path, GOOD.replace("tau: 0.2", "tau: 0.2\n    rate: 25"))
    assert "nodes.filter.rate" in message, message
    assert "duplicate key" in message and "line 11" in message, message
    message = load_error(tmp_path, GOOD + "seed: 4\n")
    assert "seed: duplicate key" in message and "line 12" in message, message


def test_two_publishers_on_one_topic(tmp_path):
    text = GOOD + '  source2: {type: "runtime.demo:Source", rate: 25}\n'
    message = load_error(tmp_path, text)
    assert message.startswith("nodes.source2:"), message
    assert "'signal/raw' is already published by source" in message


def test_reserved_and_illegal_node_names(tmp_path):
    assert load_error(tmp_path, GOOD + "  recorder: {}\n").startswith("nodes.recorder:")
    assert load_error(tmp_path, GOOD + "  'a b': {}\n").startswith("nodes.a b:")


def test_structural_errors():
    with pytest.raises(ConfigError, match=r"^<root>:"):
        from_dict([1, 2])
    with pytest.raises(ConfigError, match=r"^nodes:"):
        from_dict({"name": "x", "nodes": {}})
    with pytest.raises(ConfigError, match=r"^name: missing required key"):
        from_dict({"nodes": {"s": {"type": "runtime.demo:Source"}}})
    with pytest.raises(ConfigError, match=r"^nodes\.s: expected a mapping"):
        from_dict({"name": "x", "nodes": {"s": 5}})


def test_not_yaml_and_missing_file(tmp_path):
    assert "not valid YAML" in load_error(tmp_path, "name: [unclosed\n")
    with pytest.raises(ConfigError, match="No such file"):
        load(tmp_path / "missing.yaml")


def test_an_input_without_publisher_is_a_warning_and_disabled_nodes_vanish(tmp_path):
    stack = load(write(tmp_path, GOOD.replace("rate: 50}", "rate: 50, enabled: false}")))
    assert "source" not in stack.nodes
    assert stack.warnings == ["nodes.filter: input 'signal/raw' has no publisher in the stack"]


def test_overrides_are_checked_like_the_file(tmp_path):
    path = write(tmp_path, GOOD)
    assert load(path, {"nodes.sink.stop_after": 3}).config["nodes"]["sink"]["stop_after"] == 3
    with pytest.raises(ConfigError, match=r"^nodes\.sink\.stop_after: expected > 0"):
        load(path, {"nodes.sink.stop_after": -3})
    with pytest.raises(ConfigError, match=r"^seed\.x\.y: seed is not an object"):
        load(path, {"seed.x.y": 1})


def test_clock_and_period_helpers():
    assert parse_clock("lockstep") == ("lockstep", 0.0)
    assert parse_clock("realtime") == ("realtime", 1.0)
    assert parse_clock("warp=2.5") == ("realtime", 2.5)
    assert period_ns(50) == 20_000_000
    assert period_ns(0.5) == 2_000_000_000
    for bad in (0, -1, True, "50"):
        with pytest.raises(ValueError, match="expected a positive number"):
            period_ns(bad)


@pytest.mark.parametrize("command", ["up", "sim"])
def test_hil_exits_2_on_a_bad_config(tmp_path, command):
    bad = write(tmp_path, GOOD.replace("rate: 50}", "rate: -1}"))
    started = time.monotonic()
    done = (
        run_hil(command, str(bad), "--no-record", "--listen", "tcp/127.0.0.1:1", cwd=tmp_path)
        if command == "up"
        else run_hil(command, str(bad), "--no-record", cwd=tmp_path)
    )
    assert done.returncode == 2, done.stdout + done.stderr
    assert "hil: config error: nodes.source.rate: expected > 0, got -1" in done.stderr
    assert "Traceback" not in done.stderr
    assert time.monotonic() - started < 20
    assert not list(tmp_path.glob("*.logs")), "nothing may start on a bad config"


def test_hil_up_exits_2_on_a_bad_set_override(tmp_path):
    done = run_hil("up", str(DEMO), "--no-record", "--set", "nodes.sink.rat=1", cwd=tmp_path)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "nodes.sink.rat: unknown key" in done.stderr
