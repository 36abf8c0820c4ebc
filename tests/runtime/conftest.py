"""Fixtures of the runtime tests; the helpers live in ``hil_testkit`` beside this file."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hil_testkit import pick_port, read_mcap, stack_runs
from netns_kit import Pair, make_pair, remove, skip_reason


@pytest.fixture
def port() -> int:
    """A distinct free port per test, for ``--listen tcp/127.0.0.1:PORT``."""
    return pick_port()


@pytest.fixture
def node_fixtures(monkeypatch) -> str:
    """``node_fixtures`` (beside this file) importable by the processes a test starts; its name,
    for ``--set nodes.NAME.type=node_fixtures:CLASS``."""
    here = Path(__file__).resolve().parent
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(here), str(here.parents[1])]))
    return "node_fixtures"


@pytest.fixture(scope="session")
def demo_recordings(tmp_path_factory) -> dict:
    """The demo recorded once in-process and once in lockstep, shared by several tests."""
    tmp = tmp_path_factory.mktemp("demo")
    sim, up, sim_run, up_run = stack_runs(tmp, pick_port())
    assert sim_run.returncode == 0, sim_run.stdout + sim_run.stderr
    assert up_run.returncode == 0, up_run.stdout + up_run.stderr
    return {"sim": read_mcap(sim), "lockstep": read_mcap(up), "up_run": up_run, "dir": tmp}


@pytest.fixture
def pair(request) -> Pair:
    """A fresh namespace pair named after this pid; removed by a finalizer, pass or fail."""
    reason = skip_reason()
    if reason:
        pytest.skip(reason)
    pid = os.getpid()
    net = f"10.213.{(pid // 64) % 256}.{(pid % 64) * 4}"
    a, b = f"hilpa{pid}", f"hilpb{pid}"
    request.addfinalizer(lambda: [remove(ns) for ns in (a, b)])
    return make_pair(a, b, net)
