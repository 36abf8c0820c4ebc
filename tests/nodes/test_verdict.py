"""The verdict follows the scenario (runtime/config.py, runtime/check.py): a stack is held to
the spec of the shipped scenario it extends unless it names one in ``check.spec``; ``hil
check`` and the end-of-run summary say which spec judged the run and why."""

from __future__ import annotations

import json
import os
import subprocess
import textwrap
from pathlib import Path

import pytest
import yaml
from hil_testkit import REPO, hil_argv

from runtime.check import spec_for
from runtime.cli import find_config
from runtime.config import ConfigError, load, shipped_specs

HERE = Path(__file__).resolve().parent
IDLE = "user_nodes:Idle"
SPEC = shipped_specs() / "waypoints_current.yaml"


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(text))
    return path


def hil(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    """``hil ARGS`` with tests/nodes importable, as a user's installed package would be."""
    env = dict(os.environ, PYTHONPATH=f"{HERE}{os.pathsep}{REPO}")
    return subprocess.run(
        [*hil_argv(), *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=300
    )


def test_a_stack_is_held_to_the_spec_of_the_scenario_it_extends(tmp_path):
    path = write(tmp_path, "mine.yaml", "extends: waypoints_current\nname: mine\n")
    spec, why = spec_for(load(path).config)
    assert spec == SPEC
    assert why == f"the spec of the shipped scenario waypoints_current, which {path} extends"
    twin = write(tmp_path, "twin.yaml", "extends: mine.yaml\nname: twin\n")
    assert spec_for(load(twin).config)[0] == SPEC  # through a file of the user's


def test_a_shipped_scenario_keeps_its_own_spec():
    for name in ("waypoints_current", "positioning", "waypoints_noiseless"):
        spec, why = spec_for(load(find_config(name)).config)
        assert spec == shipped_specs() / f"{name}.yaml"
        assert why == f"the spec of the shipped scenario {name}"
    assert spec_for(load(find_config("demo")).config)[0] == shipped_specs() / "default.yaml"


def test_a_stack_names_its_spec_in_check_spec(tmp_path):
    own = write(tmp_path, "bounds.yaml", "extends: default.yaml\nrun: {complete: true}\n")
    path = write(tmp_path, "mine.yaml", "extends: waypoints_current\nname: m\n"
                 "check: {spec: bounds.yaml}\n")  # fmt: skip
    stack = load(path)
    assert spec_for(stack.config) == (own.resolve(), f"check.spec of {path}")
    path.write_text("extends: waypoints_current\nname: m\ncheck: {spec: positioning}\n")
    assert spec_for(load(path).config)[0] == shipped_specs() / "positioning.yaml"
    child = write(tmp_path, "child.yaml", "extends: mine.yaml\nname: child\n")
    assert spec_for(load(child).config) == (
        shipped_specs() / "positioning.yaml",
        f"check.spec of {path.resolve()}, which {child} extends",
    )
    overridden = load(path, {"check.spec": str(own)})
    assert spec_for(overridden.config) == (own.resolve(), "set by --set check.spec")


def test_a_spec_that_is_not_there_fails_at_load_with_the_file(tmp_path):
    path = write(tmp_path, "mine.yaml", "extends: waypoints_current\nname: m\n"
                 "check: {spec: nowhere.yaml}\n")  # fmt: skip
    with pytest.raises(ConfigError) as error:
        load(path)
    assert str(error.value).startswith("check.spec: nowhere.yaml: no such spec file")
    assert str(error.value).endswith(f"(in {path})")


def test_a_stack_that_extends_nothing_keeps_the_default_spec(tmp_path):
    raw = load(find_config("waypoints_current")).config
    raw = {k: v for k, v in raw.items() if k not in ("check", "processes")}
    raw["name"] = "my_pid"
    path = tmp_path / "my_pid.yaml"
    path.write_text(yaml.safe_dump(raw))
    spec, why = spec_for(load(path).config)
    assert spec == shipped_specs() / "default.yaml"
    assert why.startswith("the default spec")


@pytest.mark.slow
def test_a_swapped_controller_that_gets_nowhere_fails_the_scenarios_mission_bounds(tmp_path):
    path = write(
        tmp_path,
        "my_pid.yaml",
        f"""\
        extends: waypoints_current
        name: my_pid
        clock: {{duration: 40}}
        nodes:
          controller: {{type: "{IDLE}"}}
          supervisor: {{timeout: 30}}
        """,
    )
    run = tmp_path / "run.mcap"
    sim = hil("sim", str(path), "--record", str(run), "--quiet", cwd=tmp_path)
    assert sim.returncode == 1, sim.stdout + sim.stderr  # the mission aborted at its timeout
    reason = f"the spec of the shipped scenario waypoints_current, which {path} extends"
    assert f"spec (hil check): {SPEC} ({reason})" in sim.stdout
    check = hil("check", str(run), cwd=tmp_path)
    assert check.returncode == 1, check.stdout + check.stderr
    assert f"spec: {SPEC} ({reason})" in check.stdout
    for line in (
        "FAIL supervisor.mission_state = aborted",
        "FAIL supervisor.balls_in_order = False",
        "FAIL supervisor.final_distance = ",
    ):
        assert line in check.stdout, check.stdout
    verdict = json.loads(hil("check", str(run), "--json", cwd=tmp_path).stdout)
    assert verdict["figures"]["supervisor"]["balls_reached"] == 0
    assert verdict["spec_reason"] == reason

    copy = load(path).config  # the same stack, renamed and extending nothing: default spec
    copy = {k: v for k, v in copy.items() if k not in ("check", "processes")}
    alone = tmp_path / "alone.yaml"
    alone.write_text(yaml.safe_dump(copy))
    sim = hil("sim", str(alone), "--record", str(tmp_path / "alone.mcap"), "--quiet",
              cwd=tmp_path)  # fmt: skip
    check = hil("check", str(tmp_path / "alone.mcap"), cwd=tmp_path)
    assert check.returncode == 0, check.stdout + check.stderr
    assert f"spec: {shipped_specs() / 'default.yaml'} (the default spec" in check.stdout
