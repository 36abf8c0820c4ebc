"""``hil check``: passes on a clean lockstep run, fails naming the line on each fault.

The faults are real: a node killed with SIGKILL mid-run, a node too slow for its rate in real
time, and (doctored from the clean file with the ``mcap`` library) a seq gap, a payload that
breaks its schema, a second clock domain and a file cut short.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import time

import pytest
from check_fixtures import (
    REPO,
    SCENARIO,
    SPECS,
    check_json,
    rewrite,
    short_run_spec,
    truncate,
)
from hil_testkit import LiveHil, listen, node_pid, pick_port, run_hil
from mcap.records import Message

from runtime.check import evaluate, holds, load_spec, read_run

DURATION = 60.0


def failures(report: dict) -> list[str]:
    return report["failures"]


def named(report: dict, where: str) -> bool:
    return any(line.startswith(f"FAIL {where} ") for line in report["failures"])


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> dict:
    """A clean lockstep run of the scenario, recorded once for the module."""
    tmp = tmp_path_factory.mktemp("clean")
    path = tmp / "clean.mcap"
    up = run_hil(
        "up",
        SCENARIO,
        "--duration",
        str(DURATION),
        "--record",
        str(path),
        "--status-period",
        "100",
        *listen(pick_port()),
        cwd=tmp,
        timeout=240,
    )
    assert up.returncode == 0, up.stdout + up.stderr
    return {"path": path, "dir": tmp, "spec": short_run_spec(tmp, DURATION)}


# --- pure: bounds ---


def test_bounds_hold_and_break() -> None:
    assert holds(0, 0) and not holds(1, 0)
    assert holds(0.97, {"min": 0.95, "max": 1.05}) and not holds(0.9, {"min": 0.95})
    assert holds(-3.0, {"abs_max": 5}) and not holds(-6.0, {"abs_max": 5})
    assert not holds(None, {"max": 1}) and not holds(float("nan"), {"max": 1})
    assert holds(True, True) and not holds(False, True)


def test_wildcard_skips_missing_figures_but_named_bounds_fail() -> None:
    figures = {"topics": {"a": {"rate_ratio": None, "count": 3}}, "run": {"x": 1}}
    spec = {"topics": {"*": {"rate_ratio": {"min": 0.9}, "count": {"min": 1}}}}
    assert [v.ok for v in evaluate(figures, spec)] == [True]
    spec = {"topics": {"a": {"rate_ratio": {"min": 0.9}}, "b": {"count": {"min": 1}}}}
    lines = [v.line() for v in evaluate(figures, spec)]
    assert lines == [
        "FAIL topics.a.rate_ratio = missing  (bound: min 0.9)",
        'FAIL topics.b = absent  (bound: count {"min": 1})',
    ]
    assert evaluate(figures, {"run": {"y": 2}})[0].where == "run.y"


# --- whole runs ---


@pytest.mark.slow
def test_clean_lockstep_run_passes(clean) -> None:
    code, report = check_json(clean["path"], clean["spec"], run_hil, clean["dir"])
    assert code == 0 and report["ok"], failures(report)
    figures = report["figures"]
    run = figures["run"]
    assert run["summary"] and run["message_indexes"] and run["statistics"]
    assert run["one_clock_domain"] and not run["truncated"] and run["complete"]
    assert abs(run["epoch_ns"] / 1e9 - time.time()) < 3600, "lockstep time is not wall-like"
    nav = figures["topics"]["nav/state"]
    assert nav["nominal_hz"] == 50.0 and abs(nav["rate_ratio"] - 1.0) < 1e-6
    assert nav["seq_gaps"] == 0 and nav["decode_failures"] == 0
    assert figures["supervisor"]["balls_reached"] >= 1
    assert len(report["verdicts"]) > 100


@pytest.mark.slow
def test_default_spec_of_the_scenario_is_used_and_table_is_readable(clean) -> None:
    result = run_hil("check", str(clean["path"]), cwd=clean["dir"])
    assert f"spec: {SPECS / (SCENARIO + '.yaml')}" in result.stdout
    assert "nav/state" in result.stdout and "periods, jitter and gaps" in result.stdout
    # a 60 s run of a 900 s mission does not complete it: the shipped spec says so by name
    assert result.returncode == 1
    assert "FAIL supervisor.mission_state = running" in result.stdout
    assert "FAIL supervisor.balls_in_order = False" in result.stdout


@pytest.mark.slow
def test_injected_seq_gap_and_bad_payload_fail_by_name(clean, tmp_path) -> None:
    def edit(topic: str, message: Message) -> Message | None:
        if topic == "nav/state" and 100 <= message.sequence < 105:
            return None
        if topic == "nav/current" and message.sequence == 50:
            data = message.data.replace(b'"V_c":', b'"V_c":"fast","was":')
            return dataclasses.replace(message, data=data)
        return message

    doctored = rewrite(clean["path"], tmp_path / "gap.mcap", edit)
    code, report = check_json(doctored, clean["spec"], run_hil, tmp_path)
    assert code == 1
    assert "FAIL topics.nav/state.seq_gaps = 5  (bound: == 0)" in failures(report)
    assert named(report, "topics.nav/current.decode_failures")
    assert report["figures"]["topics"]["nav/current"]["failure_reasons"] == {"schema": 1}
    assert named(report, "topics.nav/state.longest_gap_periods")  # 5 lost = 6 periods apart
    assert len(failures(report)) == 3, failures(report)


@pytest.mark.slow
def test_a_second_clock_domain_is_caught(clean, tmp_path) -> None:
    def edit(topic: str, message: Message) -> Message | None:
        if topic == "sensors/gyro" and message.sequence == 10:
            return dataclasses.replace(message, log_time=10**9, publish_time=10**9)
        return message

    doctored = rewrite(clean["path"], tmp_path / "clocks.mcap", edit)
    code, report = check_json(doctored, clean["spec"], run_hil, tmp_path)
    assert code == 1
    assert named(report, "run.one_clock_domain")


@pytest.mark.slow
def test_truncated_file_says_so_and_reports_what_was_there(clean, tmp_path) -> None:
    cut = truncate(clean["path"], tmp_path / "cut.mcap")
    run = read_run(cut)
    assert run.truncated
    assert sum(len(t.log_time) for t in run.topics.values()) > 0
    result = run_hil("check", str(cut), "--spec", str(clean["spec"]), cwd=tmp_path)
    assert result.returncode == 1
    assert "TRUNCATED" in result.stdout
    assert "FAIL run.truncated = True" in result.stdout
    assert "FAIL run.summary = False" in result.stdout
    assert "nav/state" in result.stdout


@pytest.mark.slow
def test_killed_node_fails_by_name(tmp_path) -> None:
    path = tmp_path / "killed.mcap"
    up = LiveHil(
        "up",
        SCENARIO,
        "--duration",
        str(DURATION),
        "--record",
        str(path),
        "--status-period",
        "100",
        *listen(pick_port()),
        cwd=tmp_path,
    )
    try:
        deadline = time.monotonic() + 60
        pid = None
        while pid is None and time.monotonic() < deadline:
            pid = node_pid(up.popen.pid, "controller")
            time.sleep(0.05)
        assert pid is not None, up.text()
        time.sleep(1.5)
        os.kill(pid, signal.SIGKILL)
        assert up.wait(120) != 0, up.text()
    finally:
        up.kill()
    code, report = check_json(path, short_run_spec(tmp_path, DURATION), run_hil, tmp_path)
    assert code == 1
    assert named(report, "run.duration_s"), failures(report)
    assert not report["figures"]["run"]["truncated"]


@pytest.mark.slow
def test_slowed_node_breaks_its_rate_bound(tmp_path, node_fixtures) -> None:
    path = tmp_path / "slow.mcap"
    up = LiveHil(
        "up",
        SCENARIO,
        "--clock",
        "realtime",
        "--duration",
        "6",
        "--record",
        str(path),
        "--status-period",
        "100",
        "--set",
        f"nodes.controller.type={node_fixtures}:SlowController",
        *listen(pick_port()),
        cwd=tmp_path,
    )
    try:
        assert up.wait(120) == 0, up.text()
    finally:
        up.kill()
    code, report = check_json(path, SPECS / "default.yaml", run_hil, tmp_path)
    assert code == 1
    ratio = report["figures"]["topics"]["thrusters/cmd"]["rate_ratio"]
    assert ratio < 0.8, ratio
    assert named(report, "topics.thrusters/cmd.rate_ratio"), failures(report)
    assert named(report, "topics.control/debug.rate_ratio"), failures(report)


PAPER_SCENARIOS = (
    "positioning",
    "positioning_current",
    "waypoints",
    "waypoints_current",
    "waypoints_fast",
)


def test_spec_files_ship_for_every_scenario() -> None:
    for name in [*PAPER_SCENARIOS, *(f"{s}_noiseless" for s in PAPER_SCENARIOS)]:
        assert (REPO / "configs" / f"{name}.yaml").exists(), name
        spec = SPECS / f"{name}.yaml"
        assert spec.exists(), name
        loaded = load_spec(spec)
        assert loaded["run"]["truncated"] is False and "*" in loaded["topics"], name
        assert json.dumps(loaded)
