"""The thruster node's rules with the emulated backend (no hardware), and the load-time checks."""

from __future__ import annotations

import pytest

from nodes.math import thrusters as thr
from runtime import config
from runtime.config import ConfigError

NS = 1_000_000_000


def stack(backend: str = "emulated", clock: str = "lockstep", **thrusters) -> dict:
    return {
        "name": "t",
        "clock": {"mode": clock},
        "nodes": {"thrusters": {"backend": backend, **thrusters}, "controller": {"rate": 25}},
    }


def build(**kw):
    return config.from_dict(stack(**kw)).build("thrusters")


def msg(t: float, **payload) -> dict:
    ns = round(t * NS)
    return {"stamp": {"sec": ns // NS, "nsec": ns % NS}, "seq": 0, **payload}


def cmd(t: float, F_l: float, F_r: float, failsafe: bool = False) -> dict:
    return msg(t, tau_u=F_l + F_r, tau_r=0.0, thrust=[F_l, F_r], failsafe=failsafe)


def test_emulated_behaviour_is_the_math_of_nodes_math_thrusters():
    node = build(time_constant=0.2)
    params = thr.ThrusterParams(time_constant=0.2)
    state = thr.ThrusterState()
    for k in range(30):
        t = k * 0.02
        F = (2000.0 if k < 20 else 100.0, -300.0)
        out = node.step(t, {"thrusters/cmd": cmd(t - 0.01, *F)})["thrusters/state"]
        state, expected = thr.step(state, *F, 0.02, params)
        assert out["thrust"] == [expected.F_l, expected.F_r]
        assert out["saturated"] == [expected.saturated_l, expected.saturated_r]
        assert (out["tau_u"], out["tau_r"]) == (expected.tau_u, expected.tau_r)
    assert set(node.inputs) == {"thrusters/cmd"}  # the emulated stacks need no safety topics


def test_watchdog_default_is_three_controller_periods_and_zeroes():
    node = build(time_constant=0.0)
    assert node.watchdog == pytest.approx(3 / 25)
    c = cmd(0.0, 500.0, 500.0)
    assert node.step(0.1, {"thrusters/cmd": c})["thrusters/state"]["thrust"] == [500.0, 500.0]
    out = node.step(0.14, {"thrusters/cmd": c})["thrusters/state"]
    assert out["thrust"] == [0.0, 0.0] and out["watchdog"]


def test_the_step_exactly_a_watchdog_after_the_last_command_zeroes():
    """At 50 Hz beside a 25 Hz controller a step falls exactly three controller periods after
    the last command: that step zeroes, not the next one a period later (0.16 - 0.04 is not
    above 0.12 in floating point: the age is counted in whole nanoseconds)."""
    node = build(time_constant=0.0)
    c = cmd(0.04, 500.0, 500.0)
    assert node.step(0.14, {"thrusters/cmd": c})["thrusters/state"]["thrust"] == [500.0, 500.0]
    out = node.step(0.16, {"thrusters/cmd": c})["thrusters/state"]
    assert out["thrust"] == [0.0, 0.0] and out["watchdog"]


def test_estop_wins_and_arming_is_needed_after_release():
    node = build(time_constant=0.0, safety_inputs=True)
    inputs = {"thrusters/cmd": None, "safety/arm": None, "safety/estop": None}

    def step(t: float, **extra) -> dict:
        inputs.update(extra, **{"thrusters/cmd": cmd(t - 0.01, 400.0, 400.0)})
        return node.step(t, inputs)

    assert step(0.02)["thrusters/state"]["thrust"] == [400.0, 400.0]  # emulated starts armed
    out = step(0.04, **{"safety/estop": msg(0.03, engaged=True, source="t")})
    assert out["thrusters/state"]["thrust"] == [0.0, 0.0]
    assert out["bridge/status"]["state"] == "estop"
    out = step(0.06, **{"safety/arm": msg(0.05, arm=True, source="t")})
    assert out["thrusters/state"]["thrust"] == [0.0, 0.0]
    assert out["bridge/status"]["reason"] == "arm refused: e-stop engaged"
    out = step(0.08, **{"safety/estop": msg(0.07, engaged=False, source="t")})
    assert out["thrusters/state"]["thrust"] == [0.0, 0.0]  # released: still disarmed
    out = step(0.10)  # the held arm message is not a new request
    assert out["thrusters/state"]["thrust"] == [0.0, 0.0]
    out = step(0.12, **{"safety/arm": msg(0.11, arm=True, source="t")})
    assert out["thrusters/state"]["thrust"] == [400.0, 400.0]


def test_slew_rate_limits_the_change_per_step_but_not_zeroing():
    node = build(time_constant=0.0, slew_rate=1000.0)
    thrust = [
        node.step(k * 0.02, {"thrusters/cmd": cmd(k * 0.02 - 0.01, 100.0, -100.0)})[
            "thrusters/state"
        ]["thrust"]
        for k in range(1, 8)
    ]
    assert thrust[0] == [20.0, -20.0] and thrust[4] == [100.0, -100.0]
    out = node.step(0.16, {"thrusters/cmd": cmd(0.15, 0.0, 0.0, failsafe=True)})
    assert out["thrusters/state"]["thrust"] == [0.0, 0.0]


@pytest.mark.parametrize("backend", ["serial", "mavlink"])
@pytest.mark.parametrize("clock", ["lockstep", "warp=10"])
def test_hardware_refuses_lockstep_at_load(backend, clock):
    with pytest.raises(ConfigError) as error:
        config.from_dict(stack(backend, clock))
    assert str(error.value).startswith(f"nodes.thrusters: backend: {backend} drives real")
    assert "use --clock realtime" in str(error.value)


def test_hardware_loads_in_real_time_without_opening_anything():
    node = config.from_dict(stack("serial", "realtime", serial={"port": "/nonexistent"})).build(
        "thrusters"
    )
    assert node.backend.port is None and not node.armed
    assert set(node.inputs) == {"thrusters/cmd", "safety/arm", "safety/estop"}


@pytest.mark.parametrize("name", ["hil_serial", "hil_mavlink"])
def test_shipped_hil_stacks_are_the_waypoint_mission_on_a_bridge(name):
    from runtime.cli import find_config

    hil = config.load(find_config(name))
    base = config.load(find_config("waypoints_current"))
    assert hil.config["clock"]["mode"] == "realtime"
    assert hil.config["nodes"]["supervisor"] == base.config["nodes"]["supervisor"]
    assert hil.config["nodes"]["thrusters"]["backend"] == name.removeprefix("hil_")
    assert set(hil.nodes) == set(base.nodes)


def test_bad_thrust_map_fails_at_load_with_the_node_path():
    with pytest.raises(ConfigError, match=r"^nodes\.thrusters: thrust map"):
        config.from_dict(stack("serial", "realtime", left={"map": "/no/such.yaml"}))
