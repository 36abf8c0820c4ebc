"""A ROS 2 controller in the loop, on real rclpy over Fast DDS: ``hil up`` of a stack from
``configs/ros2_waypoints.yaml`` under ``--clock warp=2``, with the ros2 bridge in the
controller's place and ``examples/ros2_controller/controller.py`` (use_sim_time on the
bridge's /clock) as a process of its own, the whole run inside a loopback-only network
namespace (tests/nodes/ros2_scenario.py under ``unshare -n``).

The mission (the first two way-points, with the current) completes and ``hil check`` passes
with the stack's spec; the controller killed mid-run gives zero thrust within the thrusters'
watchdog and a mission/status that says why, and started again (no ``hil arm``: these
thrusters never disarm) it takes the mission on from the same way-point; a flood of garbage
commands is dropped and counted by the bridge and the vehicle does not feel it.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hil_testkit import read_mcap, run_hil

from runtime.config import shipped_specs

pytestmark = [
    pytest.mark.slow,
    pytest.mark.timing,
    # a warped real-time stack, the bridge's DDS participant and the ROS 2 controller: 1.1-1.2
    # cores of CPU measured per test, so a core's share starved them on a slow host (the mission
    # failsafe for want of a fresh command, the thrusters' watchdog 13-17 s on)
    pytest.mark.cores(1.5),
    pytest.mark.skipif(shutil.which("unshare") is None, reason="no unshare (util-linux)"),
    pytest.mark.skipif(os.geteuid() != 0, reason="unshare -n needs root"),
]

SCENARIO = Path(__file__).resolve().with_name("ros2_scenario.py")
WARP = 2
WATCHDOG_S = 0.12  # configs/ros2_waypoints.yaml: nodes.thrusters.watchdog
THRUSTERS_PERIOD_S = 0.02

SPEC = """\
# The ros2_waypoints spec with room for the shared 2-core host, which now and then stalls a
# whole real-time stack at warp {warp} for a few ticks (gaps and latency of every topic at once:
# gaps of 8-20 periods of the 50 Hz plant topics at a load of 5-9, with or without the garbage
# flood); the mission's bounds stay as shipped. The latency p99 of ros2/status (1 Hz, about 64
# messages in a run) is its first message's: the bridge opens its DDS participant in its first
# step, 1.0-1.9 s on this host, and that message leaves that late (p99 0.42-0.73 s measured)
extends: {spec}
topics:
  "*": {{rate_ratio: {{min: 0.9, max: 1.1}}, longest_gap_periods: {{max: 40.0}},
         latency_p99_s: {{max: 1.0}}}}
  # stamped on the orchestrator's side of a warped clock: seconds, whatever the controller
  health/nodes: {{latency_p99_s: null}}
# at warp {warp} the DDS round trip counts {warp} times in run time (p99 about 0.11 s against the
# thrusters' 0.12 s watchdog), so a stall of the host trips a failsafe now and then (once in a
# CI run of 2026-12-20); the mission's bounds (every ball in order, the final distance) stay
supervisor:
  failsafe_events: {{max: 3}}
"""


def stack(folder: Path, duration: float, timeout: float) -> Path:
    path = folder / "ros2.yaml"
    path.write_text(
        f"extends: ros2_waypoints\n"
        f"name: ros2_first_points\n"
        f"clock: {{duration: {duration}}}\n"
        f"check: {{spec: spec.yaml}}\n"
        f"nodes:\n"
        f"  supervisor: {{waypoints: [[15, 0], [30, 0]], epsilon: [5], hold: 10, "
        f"timeout: {timeout}}}\n"
    )
    spec = shipped_specs() / "ros2_waypoints.yaml"
    (folder / "spec.yaml").write_text(SPEC.format(warp=WARP, spec=spec))
    return path


def run(folder: Path, *extra: str, duration: float = 150, timeout: float = 140) -> dict:
    """One run in its own network namespace; the scenario's JSON result, with the record."""
    out, record = folder / "result.json", folder / "run.mcap"
    argv = [sys.executable, str(SCENARIO), str(stack(folder, duration, timeout)), "--out",
            str(out), "--record", str(record), "--warp", str(WARP), *extra]  # fmt: skip
    script = "ip link set lo up && exec " + " ".join(f"'{a}'" for a in argv)
    done = subprocess.run(
        ["unshare", "-n", "sh", "-c", script], cwd=folder, capture_output=True, text=True,
        timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    result = json.loads(out.read_text())
    result["record"] = record
    return result


def check(folder: Path, record: Path) -> dict:
    done = run_hil("check", str(record), "--json", cwd=folder)
    verdict = json.loads(done.stdout)
    verdict["code"] = done.returncode
    return verdict


def stamp(message: dict) -> float:
    return message["stamp"]["sec"] + message["stamp"]["nsec"] * 1e-9


def test_a_ros2_controller_completes_the_first_way_points_under_warp(tmp_path):
    result = run(tmp_path)
    assert result["up_code"] == 0, result["up"]
    assert "ros2_first_points: complete" in result["up"], result["up"]
    counts = json.loads(result["controller"])
    assert counts["commands"] > 500, counts
    verdict = check(tmp_path, result["record"])
    assert verdict["code"] == 0, verdict["failures"]
    assert verdict["spec"] == str(tmp_path / "spec.yaml")
    figures = verdict["figures"]
    assert figures["supervisor"]["mission_state"] == "complete"
    assert figures["supervisor"]["balls_in_order"] is True
    rec = read_mcap(result["record"])
    status = list(rec.decoded("ros2/status"))
    final = status[-1]
    assert final["forwarded"] > 500, final
    # nothing malformed came; "stale" counts the commands that a stall of the host delayed
    # past nodes.controller.stale, which are not forwarded
    assert final["dropped"] == final["dropped_stale"] < 0.02 * final["received"], final
    print(
        f"warp {WARP}: final distance {figures['supervisor']['final_distance']:.2f} m, "
        f"forwarded {final['forwarded']}, superseded {final['superseded']}, "
        f"stale {final['dropped_stale']}, "
        f"thrusters/cmd latency p99 {figures['topics']['thrusters/cmd']['latency_p99_s']} s"
    )


def test_a_killed_ros2_controller_zeroes_thrust_says_why_and_a_restarted_one_goes_on(tmp_path):
    """Killed: zero thrust within the watchdog, failsafe on mission/status with the reason.
    Restarted: the mission goes on from the same way-point with no ``hil arm``, since the
    emulated thrusters of this stack stay armed through the watchdog (the watchdog zeroes
    thrust, it does not disarm); the new controller's thrust speeds the vehicle up again and
    it closes in on the active way-point."""
    result = run(tmp_path, "--kill-at", "10", "--restart-at", "15", duration=40, timeout=140)
    assert result["killed_at_ns"] is not None and result["restarted_at_ns"] is not None, result
    rec = read_mcap(result["record"])
    killed, restarted = result["killed_at_ns"] * 1e-9, result["restarted_at_ns"] * 1e-9
    cmds = list(rec.decoded("thrusters/cmd"))
    before = [m for m in cmds if stamp(m) < restarted]
    assert sum(any(m["thrust"]) for m in before) > 50, "the first controller never commanded"
    last_cmd = max(stamp(m) for m in before)
    assert last_cmd < killed + 0.5, (last_cmd, killed)  # nothing forwarded after the kill
    # killed: the watchdog zeroes thrust, the mission is failsafe and says why
    bound = last_cmd + WATCHDOG_S + 2 * THRUSTERS_PERIOD_S
    thrust = list(rec.decoded("thrusters/state"))
    after = [m for m in thrust if bound < stamp(m) < restarted]
    assert after and all(m["watchdog"] for m in after), "thrust not zeroed by the watchdog"
    bridge = list(rec.decoded("bridge/status"))
    tripped = next(m for m in bridge if stamp(m) > last_cmd and m["watchdog"])
    assert stamp(tripped) <= bound and tripped["command"] == [0.0, 0.0], tripped
    # the thrust command is zero from then on (the applied thrust follows with the emulated
    # thrusters' lag of 0.2 s)
    held = [m for m in bridge if stamp(tripped) <= stamp(m) < restarted]
    assert all(m["command"] == [0.0, 0.0] for m in held), held
    mission = list(rec.decoded("mission/status"))
    late = [m for m in mission if last_cmd + 1.5 < stamp(m) < restarted]
    assert late and all(m["state"] == "failsafe" for m in late), late
    assert "controller: thrusters/cmd is stale" in late[-1]["reason"], late[-1]
    silent = [m for m in rec.decoded("ros2/status") if last_cmd + 1.0 < stamp(m) < restarted]
    assert silent and silent[-1]["state"] == "silent", silent[-1:]
    assert "no command from ROS 2" in silent[-1]["reason"]
    # restarted: commands flow again, the mission leaves failsafe (for the same way-point: the
    # supervisor did not switch while in failsafe) and the thrust is not zero
    active = ("running", "positioning")
    resumed = next((m for m in mission if stamp(m) > restarted and m["state"] in active), None)
    assert resumed is not None, f"still {mission[-1]['state']} after the restart: {mission[-1]}"
    t_resumed = stamp(resumed)
    assert resumed["reached"][: len(late[-1]["reached"])] == late[-1]["reached"], resumed
    assert resumed["sigma"] >= late[-1]["sigma"], (late[-1], resumed)
    assert mission[-1]["state"] in active, mission[-1]
    again = json.loads(result["restarted"])
    assert again["commands"] > 100 and again["done"] == "interrupted", again
    moving = [m for m in thrust if stamp(m) > t_resumed and not m["watchdog"] and any(m["thrust"])]
    assert len(moving) > 100, "no thrust after the restart"
    assert list(rec.decoded("ros2/status"))[-1]["state"] == "commanding"
    # no hil arm: these thrusters were armed all along (the watchdog never disarms)
    assert {m["state"] for m in bridge} == {"armed"}, {m["state"] for m in bridge}
    # progress, on the true state: in failsafe the surge speed through the water only decays
    # (drag; the current moves the vehicle over ground, not through the water), so a rise of
    # u_r after the restart is the new controller's thrust; and the vehicle closes in on the
    # active way-point
    truth = list(rec.decoded("truth/state"))
    at_resume = next(m for m in truth if stamp(m) >= t_resumed)
    later = [m for m in truth if stamp(m) > t_resumed]
    gained = max(m["u_r"] for m in later) - at_resume["u_r"]
    assert gained > 0.08, (at_resume, max(later, key=lambda m: m["u_r"]))
    goal = list(rec.decoded("mission/target"))[-1]["p_sigma"]
    assert goal == [30.0, 0.0], goal  # stack(): the last way-point

    def distance(m: dict) -> float:
        return math.hypot(m["x"] - goal[0], m["y"] - goal[1])

    closed = distance(at_resume) - distance(later[-1])
    assert closed > 2.0, (at_resume, later[-1])
    print(
        f"last command {last_cmd - killed:+.3f} s from the kill; watchdog at "
        f"{stamp(tripped) - last_cmd:.3f} s; mission/status: {late[-1]['reason']!r}; "
        f"restarted at {restarted - killed:.1f} s after the kill, running again "
        f"{t_resumed - restarted:.1f} s later; u_r +{gained:.2f} m/s, {closed:.1f} m closed in "
        f"{stamp(later[-1]) - t_resumed:.1f} s"
    )


def test_a_flood_of_garbage_commands_is_dropped_counted_and_not_felt(tmp_path):
    result = run(tmp_path, "--garbage-from", "5")
    sent = result["garbage"]
    assert sum(sent.values()) > 1000 and len(sent) == 5, sent
    assert result["up_code"] == 0, result["up"]
    rec = read_mcap(result["record"])
    status = list(rec.decoded("ros2/status"))
    final = status[-1]
    # once the flow is established (discovery matches the two ends at different moments, so
    # the first few may be lost on the way), what is sent is counted: from the first status
    # that counted one to a second (of run time) before the last status (the last second may
    # still have been on its way), at least 90 % of it (a flood overruns the subscription's
    # KEEP_LAST history now and then: 1,134 of 1,176 once on a loaded host); none twice
    first = next(m for m in status if m["dropped"] > 0)

    def sent_by(t_ns: int) -> dict[str, int]:
        return ([n for sent_ns, n in result["garbage_series"] if sent_ns <= t_ns] or [{}])[-1]

    def ns(message: dict) -> int:
        return message["stamp"]["sec"] * 1_000_000_000 + message["stamp"]["nsec"]

    start, end = sent_by(ns(first)), sent_by(ns(final) - 1_000_000_000)

    def between(*kinds: str) -> int:
        return sum(end.get(k, 0) - start.get(k, 0) for k in kinds)

    assert between("nan") > 200, (start, end)
    for field, kinds in (("nonfinite", ("nan", "inf")), ("range", ("range", "thrust_range")),
                         ("length", ("length",))):  # fmt: skip
        counted = final[f"dropped_{field}"] - first[f"dropped_{field}"]
        assert counted >= 0.9 * between(*kinds), (field, first, final, start, end)
    bad = final["dropped_nonfinite"] + final["dropped_range"] + final["dropped_length"]
    assert bad <= sum(sent.values()), final
    cmds = list(rec.decoded("thrusters/cmd"))
    assert max(abs(f) for m in cmds for f in m["thrust"]) <= 1500.0
    assert all(abs(m["tau_u"]) < 1e6 for m in cmds)  # 1e9 N never reached the thrusters
    # the mission completes, and never for want of a command: no failsafe names the controller
    # (one that a stall of the shared host causes elsewhere, nav/state stale, is not the flood's)
    assert "ros2_first_points: complete" in result["up"], result["up"]
    failsafe = [m["reason"] for m in rec.decoded("mission/status") if m["state"] == "failsafe"]
    assert not [r for r in failsafe if "controller" in r or "thrusters/cmd" in r], failsafe
    # and the vehicle does not feel it: the whole hil check with the stack's spec (every ball
    # in order, the final distance, the watchdog's time, every topic's rate, gaps and latency)
    verdict = check(tmp_path, result["record"])
    assert verdict["code"] == 0, verdict["failures"]
    assert verdict["spec"] == str(tmp_path / "spec.yaml")
    figures = verdict["figures"]
    print(
        f"garbage sent {sent}, dropped {final['dropped']}, forwarded {final['forwarded']}; "
        f"final distance {figures['supervisor']['final_distance']:.2f} m, watchdog "
        f"{figures['supervisor']['watchdog_time_s']:.2f} s, failsafe events "
        f"{figures['supervisor']['failsafe_events']}, thrusters/cmd latency p99 "
        f"{figures['topics']['thrusters/cmd']['latency_p99_s']} s"
    )
