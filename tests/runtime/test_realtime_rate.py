"""In real time a 50 Hz loop holds its rate over 20 s.

``hil up demo --clock realtime --duration 20`` (sink stop_after raised so the duration ends it):
the MCAP holds about 1000 ``signal/raw`` messages (+-1 %), every seq of every topic, and the
nodes' own ``stats/*`` report a p99 wake-up lateness below a loose bound. The bound grows
with the host's own floor, measured side by side: a process of the test (``WakeupProbe``)
waits for the same deadlines the same way (``wait_until``, ``clock.spin``) for as long as the
run, with nothing of the stack in it; on a host that wakes its threads late, the stack's loops
may be that late and some more, not more than that. The recorder's receive times give an
independent look at the same thing (lateness plus transport).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hil_testkit import DEMO, listen, read_mcap, run_hil
from wakeup_probe import WakeupProbe

from runtime.config import load

# the machine to itself: beside two real-time stacks its loop's p99 reached 17-54 ms in some
# one-second windows (CI, three workers)
pytestmark = [pytest.mark.slow, pytest.mark.timing, pytest.mark.cores("all")]

DURATION_S = 20
RATE_HZ = 50
JITTER_P99_BOUND_S = 5e-3
"""The bound of the median window's p99 lateness on a host that wakes its threads on time [s]."""

FLOOR_FACTOR = 3.0
"""On a host that does not, the bound is this many times the host's own floor (the probe's)."""

SPIN_S = load(DEMO).config["clock"]["spin"]
"""How long before a deadline the run's nodes stop sleeping and watch the clock [s]."""


def test_a_50_hz_loop_holds_its_rate_for_20_s(tmp_path, port):
    out = tmp_path / "rt.mcap"
    with WakeupProbe(1.0 / RATE_HZ, SPIN_S) as probe:
        done = run_hil(
            "up", str(DEMO), "--clock", "realtime", "--duration", str(DURATION_S),
            "--set", "nodes.sink.stop_after=1000", "--record", str(out), *listen(port),
            cwd=tmp_path, timeout=DURATION_S + 60,
        )  # fmt: skip
    floor = list(probe.p99_per_second().values())
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"duration {DURATION_S} s reached" in done.stdout
    rec = read_mcap(out)

    expected = DURATION_S * RATE_HZ
    for topic in ("signal/raw", "signal/filtered"):
        count = len(rec.messages[topic])
        assert abs(count - expected) <= 0.01 * expected, (topic, count)
    summary = len(rec.messages["signal/summary"])
    assert abs(summary - DURATION_S * 10) <= 2, summary

    for topic, messages in rec.messages.items():  # nothing lost on the way to the recorder
        seqs = [json.loads(m.data)["seq"] for m in messages]
        assert seqs == list(range(len(seqs))), topic
    assert json.loads(rec.metadata["recording"]["seq_gaps"]) == {}

    bound = max(JITTER_P99_BOUND_S, FLOOR_FACTOR * float(np.median(floor)))
    lines = [
        f"host floor (a process of the test, {RATE_HZ} Hz): p99 median {1e3 * np.median(floor):.3f}"
        f" ms / worst window {1e3 * max(floor):.3f} ms over {len(floor)} windows;"
        f" bound on the nodes' p99 median {1e3 * bound:.3f} ms"
    ]
    for node in ("source", "filter", "sink"):
        stats = rec.decoded(f"stats/{node}")
        assert len(stats) >= DURATION_S - 2, node
        assert all(s["clock"] == "realtime" for s in stats)
        p50 = np.array([s["jitter_p50_s"] for s in stats])
        p99 = np.array([s["jitter_p99_s"] for s in stats])
        worst = max(s["jitter_max_s"] for s in stats)
        last = stats[-1]
        rates = [s["rate_hz"] for s in stats[1:]]  # the first window also holds the t = 0 step
        lines.append(
            f"realtime {node:<6} {last['period_hz']:g} Hz:"
            f" jitter p50 {1e3 * np.median(p50):.3f} ms,"
            f" p99 median {1e3 * np.median(p99):.3f} ms / worst window {1e3 * p99.max():.3f} ms,"
            f" max {1e3 * worst:.3f} ms, overruns {last['overruns']}, steps {last['steps']},"
            f" window rates {min(rates):g}..{max(rates):g} Hz"
        )
        assert np.median(p99) < bound, "\n".join((lines[0], lines[-1]))
        assert np.quantile(p99, 0.9) < 2 * bound, "\n".join((lines[0], lines[-1]))
        assert last["overruns"] <= 0.01 * last["steps"], lines[-1]
        assert last["rejects"] == 0
        assert np.median(rates) == pytest.approx(last["period_hz"]), lines[-1]

    # Independent of the nodes' self-report: receive time at the recorder minus the stamp.
    delay = np.array([m.log_time - m.publish_time for m in rec.messages["signal/raw"]]) / 1e9
    lines.append(
        f"realtime recorder: signal/raw stamp-to-record delay p50 {1e3 * np.median(delay):.3f} ms,"
        f" p99 {1e3 * np.quantile(delay, 0.99):.3f} ms, count {len(delay)}"
    )
    print("\n" + "\n".join(lines))
    assert np.quantile(delay, 0.99) < 0.05, lines[-1]
    assert delay.min() >= 0
