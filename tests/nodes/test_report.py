"""The mission report reads the recording back: a message that fails its schema (a tool's or an
intruder's garbage, which the recorder keeps as it came) is left out and counted, never a crash."""

from __future__ import annotations

from hil_testkit import REPO

from nodes.report import mission_figures, summary_lines
from runtime.codec import Registry
from runtime.config import load
from runtime.mcap_log import McapLog

MS = 1_000_000


def test_a_garbage_message_on_a_read_topic_is_left_out_and_counted(tmp_path):
    stack = load(REPO / "configs" / "waypoints_current.yaml")
    registry = Registry(stack.schema_dirs())
    path = tmp_path / "run.mcap"
    log = McapLog(path, registry, stack.vehicle)
    state = {"thrust": [0.0, 0.0], "tau_u": 0.0, "tau_r": 0.0, "saturated": [False, False]}
    for seq in range(50):
        t_ns = seq * 20 * MS
        truth = {"x": 0.1 * seq, "y": 0.0, "psi": 0.0, "u_r": 0.5, "v_r": 0.0, "r": 0.0}
        truth.update(vcx=0.1, vcy=0.1)
        thrusters = {**state, "saturated": [seq < 10, False], "watchdog": False}
        for topic, type_name, payload in (
            ("truth/state", "auv.TruthState", truth),
            ("thrusters/state", "auv.ThrusterState", thrusters),
        ):
            data = registry.encode(type_name, payload, t_ns, seq)
            log.write(topic, type_name, data, t_ns, t_ns, seq)
    garbage = b'{"stamp":{"sec":0,"nsec":500000000},"seq":99,"node":"sensors","steps":3}'
    log.write("thrusters/state", "auv.ThrusterState", garbage, 500 * MS, 500 * MS, 99)
    log.write("thrusters/state", "auv.ThrusterState", b"not json", 510 * MS, 510 * MS, 100)
    log.finish()

    figures = mission_figures(stack.config, path)
    assert figures["left_out"] == {"thrusters/state": 2}
    assert figures["saturation_time_s"] == 10 * 0.02
    assert figures["final_distance"] > 0
    assert any("failing their schema: thrusters/state 2" in line for line in summary_lines(figures))
