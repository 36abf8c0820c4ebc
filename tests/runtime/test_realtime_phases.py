"""In real time each node of a process steps on its own deadline (its phase in the tick), and
each process's ticks are staggered by its place in the run (``clock.stagger``).

``hil up demo --clock realtime`` with source, filter and sink in one process, a source that
holds the CPU for 1.5 ms per step and ``clock.slot`` 3 ms: the filter (phase 3 ms of the 20 ms
tick) and the sink (6 ms) report a wake-up lateness that does not hold the source's step, each
still steps at its rate, after the source in the tick, its data age counts its phase, and its
statistics carry the phase.
"""

from __future__ import annotations

import numpy as np
import pytest
from hil_testkit import DEMO, listen, read_mcap, run_hil

from runtime.executors.realtime import STAGGER_SPREAD, phases, stagger
from runtime.node import NS

DURATION_S = 6
BUSY_S = 0.0015
SLOT_S = 0.003
TICK_S = 0.02
"""The process's base period: gcd of source and filter (50 Hz) and sink (10 Hz)."""


@pytest.mark.slow
@pytest.mark.timing
@pytest.mark.cores("all")  # a bound of milliseconds on a real-time stack
def test_a_later_node_of_a_process_is_not_late_by_the_earlier_nodes_step(tmp_path, port):
    out = tmp_path / "phases.mcap"
    done = run_hil(
        "up", str(DEMO), "--clock", "realtime", "--duration", str(DURATION_S),
        "--set", "processes.chain=[source, filter, sink]", "--set", f"nodes.source.busy={BUSY_S}",
        "--set", f"clock.slot={SLOT_S}", "--set", "nodes.sink.stop_after=1000",
        "--record", str(out), *listen(port),
        cwd=tmp_path, timeout=DURATION_S + 60,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    rec = read_mcap(out)
    periods = [round(TICK_S * NS), round(TICK_S * NS), round(5 * TICK_S * NS)]
    phase = dict(zip(("source", "filter", "sink"), phases(periods, 1.0, SLOT_S), strict=True))
    assert phase == {"source": 0, "filter": SLOT_S, "sink": 2 * SLOT_S}
    assert phases(periods, 1.0, 0.004) == pytest.approx([0, TICK_S / 6, TICK_S / 3])  # capped
    assert phases(periods, 10.0, SLOT_S) == pytest.approx([0, TICK_S / 60, TICK_S / 30])  # warp

    stats = {node: rec.decoded(f"stats/{node}")[1:] for node in phase}  # after the first window
    lines = []
    for node, windows in stats.items():
        assert len(windows) >= DURATION_S - 2, node
        late50 = float(np.median([w["jitter_p50_s"] for w in windows]))
        step99 = float(np.median([w["step_p99_s"] for w in windows]))
        age50 = float(np.median([w["age_p50_s"] for w in windows]))
        rate = float(np.median([w["rate_hz"] for w in windows]))
        lines.append(
            f"{node}: phase {1e3 * phase[node]:.2f} ms, lateness p50 {1e3 * late50:.3f} ms,"
            f" step p99 {1e3 * step99:.3f} ms, age p50 {1e3 * age50:.3f} ms, rate {rate:g} Hz,"
            f" overruns {windows[-1]['overruns']}"
        )
        assert rate == pytest.approx(windows[-1]["period_hz"]), lines[-1]
        assert [w["phase_s"] for w in windows] == pytest.approx([phase[node]] * len(windows))
        assert windows[-1]["overruns"] <= 0.01 * windows[-1]["steps"], lines[-1]
    print("\n" + "\n".join(lines))

    assert float(np.median([w["step_p99_s"] for w in stats["source"]])) >= BUSY_S, lines
    for hops, node in enumerate(("filter", "sink"), 1):  # from a shared deadline: >= BUSY_S late
        late50 = np.median([w["jitter_p50_s"] for w in stats[node]])
        assert late50 < BUSY_S / 2, lines
        # the source's sample behind its input is one tick older per hop (each step sees the
        # input stamped strictly before t), and its own outputs leave at its phase
        age50 = np.median([w["age_p50_s"] for w in stats[node]])
        floor = hops * TICK_S + phase[node]
        assert floor <= age50 < floor + BUSY_S, lines

    # Independent of the nodes' self-report: the recorder receives each tick's filtered value
    # after the raw one it follows and at least the filter's phase after its stamp.
    raw = {m.publish_time: m.log_time for m in rec.messages["signal/raw"]}
    filtered = {m.publish_time: m.log_time for m in rec.messages["signal/filtered"]}
    common = sorted(set(raw) & set(filtered))
    assert len(common) >= (DURATION_S - 1) / TICK_S
    delay = np.array([filtered[t] - t for t in common]) / 1e9
    assert np.median(delay) >= phase["filter"], np.median(delay)
    assert np.mean([filtered[t] > raw[t] for t in common]) > 0.99


def test_the_stagger_of_a_process_grows_with_its_place_and_is_capped():
    """``clock.stagger`` per place in the run, shrunk to fit ``STAGGER_SPREAD`` of the base."""
    shift = 0.0015
    assert stagger(0, 3, TICK_S, shift) == 0.0
    assert stagger(2, 3, TICK_S, shift) == pytest.approx(2 * shift)
    assert stagger(2, 3, TICK_S, 0.01) == pytest.approx(2 * STAGGER_SPREAD * TICK_S / 3)
    assert stagger(3, 4, TICK_S / 10, 0.0005) == pytest.approx(3 * STAGGER_SPREAD * TICK_S / 40)
