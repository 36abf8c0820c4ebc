"""The paper's five runs and their noiseless twins, judged from the MCAP each run wrote.

What the closed loop must do: noiseless runs converge tightly (positioning within 0.5 m,
heading within 5 deg of phi_c + pi, u_r within 0.02 m/s of Vc, V^c within 2 %; way-point runs
visit every ball in order and end within 0.5 m); runs with the paper's noise keep the
positioning-with-current mean distance over the last 100 s below 1 m and visit every ball.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from nodes.report import mission_figures
from runtime import cli
from runtime import config as config_mod

POSITIONING = ("positioning", "positioning_current")
WAYPOINTS = ("waypoints", "waypoints_current", "waypoints_fast")


def run_recorded(name: str, tmp_path: Path) -> dict:
    """Run a shipped scenario with ``hil sim``, then read its figures back from the MCAP (once:
    not also for the node types' end-of-run summaries, which say the same)."""
    path = tmp_path / f"{name}.mcap"
    argv = ["sim", name, "--record", str(path), "--quiet"]
    code = cli.simulate(cli.parse_args(argv), summaries=False).code
    assert code == 0, f"{name}: hil sim exited {code}"
    stack = config_mod.load(cli.find_config(name))
    return {"stack": stack.config, **mission_figures(stack.config, path)}


@pytest.mark.slow
@pytest.mark.parametrize("name", POSITIONING)
def test_noiseless_positioning_converges(name: str, tmp_path: Path) -> None:
    f = run_recorded(f"{name}_noiseless", tmp_path)
    assert f["final_distance"] < 0.5
    if f["V_c"] > 0:
        assert abs(f["heading_error_deg"]) < 5.0
        assert abs(f["u_r_final"] - f["V_c"]) < 0.02
        assert abs(f["V_c_hat_error_pct"]) < 2.0


@pytest.mark.slow
@pytest.mark.parametrize("name", WAYPOINTS)
def test_noiseless_waypoints_visit_every_ball(name: str, tmp_path: Path) -> None:
    f = run_recorded(f"{name}_noiseless", tmp_path)
    assert f["balls_in_order"], f"reached {f['balls_reached']} of {f['balls_total']}"
    assert f["final_distance"] < 0.5


@pytest.mark.slow
def test_noisy_positioning_with_current_holds_station(tmp_path: Path) -> None:
    f = run_recorded("positioning_current", tmp_path)
    assert f["mean_distance_last100"] < 1.0
    print(
        f"positioning_current: mean distance over the last 100 s {f['mean_distance_last100']:.3f} m"
    )


@pytest.mark.slow
@pytest.mark.parametrize("name", WAYPOINTS)
def test_noisy_waypoints_visit_every_ball(name: str, tmp_path: Path) -> None:
    f = run_recorded(name, tmp_path)
    assert f["balls_in_order"], f"reached {f['balls_reached']} of {f['balls_total']}"
    assert f["final_distance"] < 5.0
    print(f"{name}: final distance {f['final_distance']:.3f} m")
