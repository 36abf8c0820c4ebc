"""Node types by name: the registered ones (``auv_hil.nodes`` entry points) are read once, by
``hil up``, and handed to the processes it starts (``HIL_NODE_TYPES``), which then resolve
them without walking every installed distribution; a process without them reads them itself."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

from hil_testkit import children_of, live_demo

from runtime.node import NODE_GROUP, TYPES_ENV

PROBE = (
    "import sys; from runtime.node import resolve_type; cls = resolve_type(sys.argv[1]); "
    "print(f'{cls.__module__}:{cls.__name__}', 'importlib.metadata' in sys.modules)"
)
"""Resolve one type name in a fresh process; say what it got and whether it read metadata."""


def resolve_in_a_process(name: str, **env: str) -> list[str]:
    base = {k: v for k, v in os.environ.items() if k != TYPES_ENV}
    done = subprocess.run([sys.executable, "-c", PROBE, name], env={**base, **env},
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


def installed() -> dict[str, str]:
    return {ep.name: ep.value for ep in entry_points(group=NODE_GROUP)}


def test_a_process_handed_the_types_resolves_them_without_reading_the_distributions() -> None:
    handed = json.dumps({"widget": "runtime.demo:Filter"})
    assert resolve_in_a_process("widget", **{TYPES_ENV: handed}) == ["runtime.demo:Filter", "False"]


def test_a_process_without_them_reads_the_entry_points() -> None:
    assert resolve_in_a_process("controller") == [installed()["controller"], "True"]


def test_hil_up_hands_its_node_processes_the_types_it_read(tmp_path: Path) -> None:
    key, handed = f"{TYPES_ENV}=".encode(), []
    with live_demo(tmp_path) as run:
        for pid in children_of(run.up.pid):
            environ = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
            handed += [json.loads(v[len(key) :]) for v in environ if v.startswith(key)]
    assert len(handed) == 3  # source, filter, sink
    assert all(types == installed() for types in handed), handed
