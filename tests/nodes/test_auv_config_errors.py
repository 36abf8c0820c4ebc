"""Bad AUV stacks fail at load with the YAML path of the offending key (the runtime-level cases,
such as a missing ``name`` or a duplicate key, are in tests/runtime/test_config_errors.py).

Each case starts from a shipped scenario and breaks one thing the way a user would: a missing
key, a value in the wrong unit or type, a negative rate or gain, an unknown node, an unknown
key, and the same through ``hil up --set`` and the secure profile's identities.
"""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml
from hil_testkit import REPO, run_hil

from runtime.config import ConfigError, from_dict, load

SCENARIO = REPO / "configs" / "waypoints_current.yaml"
SECURE = REPO / "configs" / "secure" / "waypoints_current.yaml"


@pytest.mark.parametrize(
    ("key", "value", "words"),
    [
        ("nodes.sensors.position.rate", -1, "expected > 0, got -1"),
        ("nodes.vehicle.rate", 0, "expected > 0, got 0"),
        ("nodes.controller.rate", "25 Hz", "expected a number, got '25 Hz'"),
        ("nodes.controller.gains.k2", "fast", "expected a number"),
        ("nodes.controller.gains.Gamma", [1, 2, 3], "expected 11..11 items"),
        ("nodes.navigation.observer.kx1", -1, "expected > 0"),
        ("nodes.supervisor.U_d", -0.5, "expected > 0"),
        ("nodes.supervisor.waypoints", [[25, "north"]], "expected a number"),
        ("nodes.supervisor.waypoints", [], "expected >= 1 items"),
        ("nodes.supervisor.epsilon", [5], "radii for 11 way-points"),
        ("nodes.sensors.heading.noise.uniform", "5%", "expected a number, got '5%'"),
        ("nodes.thrusters.backend", "warp-drive", "expected one of"),
        ("environment.current.speed", "0.2 m/s", "expected a number"),
        ("environment.current.speed", -0.2, "expected >= 0"),
        ("vehicle.initial.x", "zero", "expected a number"),
        ("vehicle.params.m", "4000 kg", "expected a number"),
        ("vehicle.params.mass", 4000, "unknown key"),
        ("nodes.controller.gainz", {"k2": 1}, "unknown key"),
        ("nodes.sonar", {}, "unknown node type 'sonar'"),
        ("nodes.sonar", {"type": "nodes.sonar:Sonar"}, "No module named"),
        ("zenoh.lease_ms", "1 s", "expected an integer"),
        ("zenoh.credentials", 5, "expected a string"),
        ("zenoh.router", ["tls"], "expected an object"),
    ],
)
def test_a_bad_auv_key_fails_with_its_path(key, value, words):
    with pytest.raises(ConfigError) as info:
        load(SCENARIO, {key: value})
    message = str(info.value)
    parent, _, last = key.rpartition(".")
    named = (key, f"{parent}: {last}:")  # the key itself (or an item in it), or checked by its node
    assert message.startswith(named), message
    assert words in message, message


@pytest.mark.parametrize(
    ("path", "words"),
    [
        (("nodes", "supervisor", "waypoints"), "nodes.supervisor.waypoints: missing required key"),
        (("nodes", "supervisor", "epsilon"), "nodes.supervisor: epsilon: expected 10 or 11"),
    ],
)
def test_a_missing_auv_key_fails_with_its_path(path, words):
    raw = yaml.safe_load(SCENARIO.read_text())
    section = raw
    for key in path[:-1]:
        section = section[key]
    del section[path[-1]]
    with pytest.raises(ConfigError, match=words):
        from_dict(copy.deepcopy(raw), SCENARIO)


def test_every_shipped_scenario_loads():
    for path in [*sorted((REPO / "configs").glob("*.yaml")), SECURE]:
        assert load(path).nodes, path


def test_hil_up_refuses_a_bad_auv_override_before_starting(tmp_path: Path):
    done = run_hil(
        "up", "waypoints_current", "--no-record", "--set", "nodes.controller.gains.k2=fast",
        "--listen", "tcp/127.0.0.1:1",
        cwd=tmp_path, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2, done.stdout + done.stderr
    assert "hil: config error: nodes.controller.gains.k2: expected a number" in done.stderr
    assert "Traceback" not in done.stderr
    assert not list(tmp_path.glob("**/*.log"))


def test_a_node_of_the_secure_profile_without_a_login_fails_as_a_config_error(tmp_path: Path):
    (tmp_path / "credentials").write_text("controller:pw\n")
    done = run_hil(
        "node", "supervisor", "--config", str(SECURE),
        "--set", f"zenoh.credentials={tmp_path / 'credentials'}",
        cwd=tmp_path, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2, done.stdout + done.stderr
    assert "zenoh.credentials: no user 'supervisor'" in done.stderr
    assert "Traceback" not in done.stderr
