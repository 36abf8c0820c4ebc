"""``hil check --plots``: the paper-style figures are written from a real recording.

A short in-process run is recorded with ``hil sim``; the figures are read back from its MCAP
file, and ||Theta~|| starts where the controller's Theta^ starts: ``mismatch`` off the model.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from nodes.common import vehicle_params
from nodes.math.control import theta
from runtime.check import read_run

pytest.importorskip("matplotlib")

FIGURES = {"xy", "velocities", "errors", "forces", "theta_error", "current"}


def hil(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("hil")
    argv = [str(exe)] if exe.exists() else [sys.executable, "-m", "runtime.cli"]
    return subprocess.run([*argv, *args], cwd=cwd, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("plots")
    path = tmp / "run.mcap"
    run = hil(
        "sim", "waypoints_current", "--duration", "40", "--record", str(path), "--quiet", cwd=tmp
    )
    assert run.returncode == 0, run.stdout + run.stderr
    return path


def test_plots_are_written_as_png(recording, tmp_path) -> None:
    out = tmp_path / "figs"
    result = hil("check", str(recording), "--plots", str(out), cwd=tmp_path)
    assert {p.stem for p in out.glob("*.png")} == FIGURES, result.stdout + result.stderr
    for png in out.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert png.stat().st_size > 10_000, png
        assert f"wrote {png}" in result.stdout


def test_theta_error_starts_at_the_configured_mismatch(recording) -> None:
    from nodes.plots import series

    config = read_run(recording).config
    s = series(config, recording)
    true_theta = np.array(theta(vehicle_params(config)))
    mismatch = config["nodes"]["controller"]["mismatch"]
    assert s["debug"]["theta_error"][0] == pytest.approx(mismatch * np.linalg.norm(true_theta))
    assert s["debug"]["theta_error_rel"][0] == pytest.approx(mismatch * np.sqrt(11))
    assert s["truth"]["t"][0] == 0.0 and s["truth"]["t"][-1] == pytest.approx(40.0, abs=0.05)
    assert len(s["truth"]["t"]) == len(s["truth"]["heading_error"])
