"""Composing a stack from a shipped scenario (runtime/config.py, README "The stack file"): one
rule for ``extends:``, node types, removal, ``--set`` and campaign axes, and every error names
the file its key came from."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from runtime import config as config_mod
from runtime.campaign import spec as campaign_spec
from runtime.cli import find_config
from runtime.config import ConfigError, load

IDLE = "user_nodes:Idle"
"""tests/nodes/user_nodes.py, importable here as a user's package would be."""


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(text))
    return path


def test_extends_takes_a_shipped_scenario_by_name(tmp_path):
    path = write(tmp_path, "mine.yaml", "extends: waypoints_current\nname: mine\n")
    stack = load(path)
    shipped = load(find_config("waypoints_current"))
    assert stack.name == "mine"
    assert stack.config["nodes"] == shipped.config["nodes"]
    assert stack.processes() == shipped.processes()


def test_extends_looks_for_a_file_first_as_the_commands_do(tmp_path):
    write(tmp_path, "waypoints_current", "extends: demo\nname: local\n")
    stack = load(write(tmp_path, "mine.yaml", "extends: waypoints_current\nname: mine\n"))
    assert set(stack.nodes) == {"source", "filter", "sink"}  # the local file, then the demo


def test_extends_an_unknown_name_fails_as_the_commands_do(tmp_path):
    path = write(tmp_path, "mine.yaml", "extends: waypoints_currnt\nname: mine\n")
    with pytest.raises(ConfigError) as command:
        find_config("waypoints_currnt")
    with pytest.raises(ConfigError) as extends:
        load(path)
    assert str(extends.value) == f"{path}: extends: {command.value}"
    assert "no such file, and no shipped config of that name" in str(extends.value)


def test_a_node_of_another_type_replaces_the_base_section(tmp_path):
    path = write(
        tmp_path,
        "mine.yaml",
        f"""\
        extends: waypoints_current
        name: mine
        nodes:
          controller: {{type: "{IDLE}", note: swapped}}
        """,
    )
    stack = load(path)
    section = stack.config["nodes"]["controller"]
    assert section["type"] == IDLE and section["note"] == "swapped"
    assert "gains" not in section and "mismatch" not in section  # none of the old type's keys
    assert section["rate"] == 25  # the new type's own default, not the base's value
    assert type(stack.nodes["controller"]).__name__ == "Idle"
    assert stack.processes()["controller"] == ["controller"]  # its place is kept


def test_a_section_of_the_same_type_merges(tmp_path):
    for section in ("{mismatch: 0.3}", "{type: controller, mismatch: 0.3}"):
        path = write(tmp_path, "mine.yaml", f"extends: waypoints_current\nname: m\n"
                     f"nodes:\n  controller: {section}\n")  # fmt: skip
        controller = load(path).config["nodes"]["controller"]
        assert controller["mismatch"] == 0.3
        assert controller["gains"]["k2"] == 1.8  # the base's gains survive


@pytest.mark.parametrize(
    "overrides",
    [
        {"nodes.controller.type": IDLE, "nodes.controller.note": "set"},
        {"nodes.controller.note": "set", "nodes.controller.type": IDLE},  # either order
    ],
)
def test_set_type_replaces_the_section(overrides):
    stack = load(find_config("waypoints_current"), overrides)
    assert stack.config["nodes"]["controller"] == {
        "type": IDLE, "note": "set", "rate": 25, "enabled": True, "on_failure": {
            "restart": 0, "backoff": 1.0, "factor": 2.0, "backoff_max": 30.0}
    }  # fmt: skip


def test_set_the_same_type_keeps_the_section():
    stack = load(find_config("waypoints_current"), {"nodes.controller.type": "controller"})
    assert stack.config["nodes"]["controller"]["gains"]["k2"] == 1.8


def test_a_campaign_axis_of_node_types_replaces_the_section(tmp_path):
    path = write(
        tmp_path,
        "swap.yaml",
        f"""\
        base: waypoints_current
        duration: 10
        axes:
          nodes.controller.type: [controller, "{IDLE}"]
        """,
    )
    campaign = campaign_spec.load(path, find_config)
    sections = [
        load(campaign.base, run.overrides(campaign.fixed)).config["nodes"]["controller"]
        for run in campaign.runs
    ]
    assert [s.get("type", "controller") for s in sections] == ["controller", IDLE]
    assert "gains" in sections[0] and "gains" not in sections[1]


def test_enabled_false_removes_a_node_and_its_place_in_processes(tmp_path):
    path = write(
        tmp_path, "mine.yaml", "extends: waypoints_current\nname: m\n"
        "nodes:\n  visualizer: {enabled: false}\n  controller: {enabled: false}\n"
    )  # fmt: skip
    stack = load(path)
    assert "visualizer" not in stack.nodes and "controller" not in stack.nodes
    assert stack.processes()["supervisor"] == ["supervisor"]
    assert "controller" not in stack.processes()
    assert "thrusters/cmd" not in stack.publisher_of()
    assert set(load(find_config("waypoints_current"), {"nodes.controller.enabled": False})
               .nodes) == set(stack.nodes) | {"visualizer"}  # fmt: skip


def test_null_over_a_base_node_is_refused_with_the_way_to_remove_it(tmp_path):
    path = write(tmp_path, "mine.yaml", "extends: waypoints_current\nname: m\n"
                 "nodes:\n  controller: null\n")  # fmt: skip
    with pytest.raises(ConfigError) as error:
        load(path)
    message = str(error.value)
    assert message.startswith("nodes.controller: null would give controller its defaults")
    assert "{enabled: false}" in message and message.endswith(f"(in {path})")
    with pytest.raises(ConfigError, match=r"^nodes\.controller: null .*enabled=false"):
        load(find_config("waypoints_current"), {"nodes.controller": None})


def test_an_error_names_the_file_its_key_came_from(tmp_path):
    base = write(tmp_path, "base.yaml", "extends: waypoints_current\nname: base\n"
                 "nodes:\n  controller: {gains: {k9: 1}}\n")  # fmt: skip
    top = write(tmp_path, "top.yaml", "extends: base.yaml\nname: top\n"
                "nodes:\n  controller: {mismatch: 0.3}\n  supervisor: {U_d: -1}\n")  # fmt: skip
    with pytest.raises(ConfigError) as error:
        load(top, {})
    assert str(error.value).startswith("nodes.controller.gains.k9: unknown key")
    assert str(error.value).endswith(f"(in {base.resolve()})")
    write(tmp_path, "base.yaml", "extends: waypoints_current\nname: base\n")
    with pytest.raises(ConfigError) as error:
        load(top)
    assert str(error.value).startswith("nodes.supervisor.U_d: expected > 0")
    assert str(error.value).endswith(f"(in {top})")
    with pytest.raises(ConfigError) as error:
        load(find_config("waypoints_current"), {"nodes.controller.gains.k2": -1})
    assert str(error.value).endswith("(from --set)")
    shipped = find_config("waypoints_current").resolve()
    with pytest.raises(ConfigError) as error:
        load(write(tmp_path, "mine.yaml", "extends: waypoints_current\nseed: -1\n"))
    assert str(error.value).endswith(f"(in {tmp_path / 'mine.yaml'})")
    assert str(shipped) not in str(error.value)


def test_the_shipped_lookup_is_the_one_of_the_commands():
    assert config_mod.find_stack("positioning") == find_config("positioning")


def test_a_swapped_controller_is_watched_as_the_controller(tmp_path):
    path = write(tmp_path, "mine.yaml", f'extends: waypoints_current\nname: m\n'
                 f'nodes:\n  controller: {{type: "{IDLE}", rate: 10}}\n')  # fmt: skip
    supervisor = load(path).nodes["supervisor"]
    assert supervisor.watch == ["navigation", "controller"]
    assert supervisor.controller == "controller"
    assert supervisor.cmd_stale == pytest.approx(1.0)  # 10 periods of the new rate
    thrusters = load(path).nodes["thrusters"]
    assert thrusters.watchdog == pytest.approx(0.3)  # 3 periods of the controller in its place
