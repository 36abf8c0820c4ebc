"""Ctrl-C on ``hil up`` and ``hil sim`` stops every node cleanly, finishes the recording and
exits 130."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from hil_testkit import (
    DEMO,
    children_of,
    gone,
    hil_argv,
    listen,
    pick_port,
    read_mcap,
    run_hil_async,
    wait_until_flowing,
)


@pytest.mark.slow
@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_sigint_stops_cleanly_and_keeps_the_recording(tmp_path: Path, clock: str) -> None:
    path = tmp_path / "interrupted.mcap"
    port = pick_port()
    up = run_hil_async(
        "up",
        str(DEMO),
        "--clock",
        clock,
        "--duration",
        "100000",
        "--record",
        str(path),
        "--set",
        "nodes.sink.stop_after=100000",
        *listen(port),
        cwd=tmp_path,
    )
    wait_until_flowing(port)
    time.sleep(0.5)  # some run time to record
    children = list(children_of(up.pid))
    assert len(children) == 4, children  # three nodes and the recorder
    up.send_signal(signal.SIGINT)
    out, err = up.communicate(timeout=60)
    assert up.returncode == 130, out + err
    assert "interrupted" in out
    assert all(gone(pid) for pid in children)
    rec = read_mcap(path)
    raw = [m.sequence for m in rec.messages["signal/raw"]]
    assert raw and raw == list(range(len(raw)))
    assert rec.metadata["recording"]["missing_at_end"] == "{}"


def test_ctrl_c_on_hil_sim_finishes_the_recording(tmp_path: Path) -> None:
    """Ctrl-C reaches the whole foreground group, the MCAP writer child included: the child
    leaves it to ``hil sim``, which hands over what it stepped and has the file finished."""
    path = tmp_path / "interrupted.mcap"
    argv = ["sim", str(DEMO), "--duration", "100000", "--set", "nodes.sink.stop_after=100000"]
    sim = subprocess.Popen(
        [*hil_argv(), *argv, "--record", str(path)],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )
    time.sleep(3.0)
    children = list(children_of(sim.pid))
    assert len(children) == 1, children  # the MCAP writer
    os.killpg(sim.pid, signal.SIGINT)
    out, err = sim.communicate(timeout=60)
    assert sim.returncode == 130, out + err
    assert "Traceback" not in err
    assert all(gone(pid) for pid in children)
    rec = read_mcap(path)
    raw = [m.sequence for m in rec.messages["signal/raw"]]
    assert len(raw) > 1000 and raw == list(range(len(raw)))
    assert int(rec.metadata["recording"]["messages"]) >= len(raw)
