"""The pure fault models (nodes/faults.py): each type, its schedule and its events, no network."""

from __future__ import annotations

import json

import numpy as np
import pytest

from nodes.faults import (
    LOST,
    NOTHING,
    Fault,
    FaultSet,
    Garbage,
    ThrusterFaults,
    garbage_bytes,
)
from runtime.codec import Registry, Reject

DT = 0.1


def run(fault: dict, t_end: float = 3.0, seed: int = 1) -> list[tuple[float, object]]:
    """Feed the sample (t,) at 10 Hz through one fault on channel ``s``."""
    faults = FaultSet("sensors", [Fault.from_config(fault, "s")], np.random.default_rng(seed))
    out = []
    for k in range(round(t_end / DT)):
        t = k * DT
        faults.update(t)
        out.append((round(t, 6), faults.apply(t, "s", (t,))))
    return out


def inside(out, start=1.0, end=2.0):
    return [v for t, v in out if start <= t < end - 1e-9]


def test_outside_its_window_a_fault_changes_nothing():
    for kind in ("off", "stuck", "garbage", "wrong", "slow", "delayed", "intermittent"):
        out = run({"type": kind, "start": 1.0, "duration": 1.0, "offset": 1.0, "p": 1.0})
        before = [(t, v) for t, v in out if t < 1.0 - 1e-9]
        after = [(t, v) for t, v in out if t >= 2.6]  # delayed: the last held sample is out
        for t, v in before + after:
            assert v == pytest.approx((t,)), (kind, t, v)


def test_off_loses_every_sample_and_intermittent_a_fraction_p():
    assert all(v is LOST for v in inside(run({"type": "off", "start": 1, "duration": 1})))
    long = run({"type": "intermittent", "start": 0, "p": 0.3}, t_end=200.0)
    lost = sum(v is LOST for _, v in long) / len(long)
    assert lost == pytest.approx(0.3, abs=0.03)


def test_stuck_holds_the_last_value_before_the_fault():
    out = run({"type": "stuck", "start": 1.0, "duration": 1.0})
    assert set(inside(out)) == {(0.9,)}
    assert dict(out)[2.0] == (2.0,)


def test_wrong_scales_and_offsets():
    out = run({"type": "wrong", "start": 1.0, "duration": 1.0, "scale": 2.0, "offset": -0.5})
    for t, v in out:
        if 1.0 <= t < 2.0 - 1e-9:
            assert v == pytest.approx((2.0 * t - 0.5,))


def test_slow_divides_the_rate():
    out = run({"type": "slow", "start": 1.0, "duration": 1.0, "divisor": 5})
    kept = [v for v in inside(out) if v is not NOTHING]
    assert kept == [pytest.approx((1.0,)), pytest.approx((1.5,))]


def test_delayed_releases_each_sample_after_its_latency():
    out = run({"type": "delayed", "start": 1.0, "latency": 0.3}, t_end=3.0)
    for t, v in out:
        if 1.0 <= t < 1.3 - 1e-9:
            assert v is NOTHING
        elif t >= 1.3:
            assert v == pytest.approx((t - 0.3,))
    jittery = run({"type": "delayed", "start": 0.0, "latency": 0.2, "jitter": 0.3}, t_end=20.0)
    ages = [t - v[0] for t, v in jittery if isinstance(v, tuple)]
    assert min(ages) >= 0.2 - 1e-9 and max(ages) <= 0.5 + DT
    assert len(set(np.round(ages, 3))) > 1, "jitter gave a fixed latency"


def test_garbage_gives_bytes_no_decoder_accepts():
    out = inside(run({"type": "garbage", "start": 1.0, "duration": 1.0, "garbage": "types"}))
    assert all(isinstance(v, Garbage) and v.kind == "types" for v in out)
    registry = Registry()
    rng = np.random.default_rng(3)
    for kind in ("bytes", "types"):
        for _ in range(50):
            data = garbage_bytes(kind, ("x", "y"), rng)
            assert isinstance(registry.decode("auv.Position", data), Reject), data
    assert isinstance(json.loads(garbage_bytes("types", ("x",), rng)), dict)


def test_events_say_when_each_fault_starts_and_ends():
    faults = FaultSet(
        "sensors",
        [
            Fault.from_config({"type": "off", "start": 1.0, "duration": 0.5}, "position"),
            Fault.from_config({"type": "stuck", "start": 2.0}, "gyro"),
        ],
        np.random.default_rng(0),
    )
    seen = []
    for k in range(40):
        seen += [(e["fault"], e["event"], e["target"], e["t"]) for e in faults.update(k * DT)]
    assert seen == [
        ("off", "start", "position", 1.0),
        ("off", "end", "position", 1.5),
        ("stuck", "start", "gyro", 2.0),
    ]
    faults.refuse(4.0, {"type": "off", "target": "sonar"}, "no sensor 'sonar'")
    (event,) = faults.update(4.0)
    assert event["event"] == "rejected" and "sonar" in event["detail"]


def test_same_seed_same_faults_other_seed_other_faults():
    spec = {"type": "intermittent", "start": 0.0, "p": 0.5}
    assert run(spec, seed=4) == run(spec, seed=4)
    assert run(spec, seed=4) != run(spec, seed=5)


def test_bad_parameters_are_refused():
    for bad in (
        {"type": "stuk"},
        {"type": "off", "duration": 0},
        {"type": "slow", "divisor": 0},
        {"type": "intermittent", "p": 1.5},
        {"type": "wrong", "offset": float("nan")},
    ):
        with pytest.raises(ValueError):
            Fault.from_config(bad, "s")


def test_one_thruster_lost_weak_or_stuck():
    faults = ThrusterFaults(
        "thrusters",
        [
            {"type": "wrong", "target": "left", "start": 1.0, "duration": 1.0, "scale": 0.5},
            {"type": "off", "target": "right", "start": 2.0, "duration": 1.0},
            {"type": "stuck", "target": "both", "start": 3.0, "duration": 1.0},
            {"type": "garbage", "target": "left", "start": 4.0, "duration": 1.0},
        ],
        np.random.default_rng(0),
    )
    got = {}
    for k in range(60):
        t = round(k * DT, 6)
        faults.set.update(t)
        got[t] = faults.apply(t, [100.0 + t, -100.0 - t])
    assert got[0.5] == ([100.5, -100.5], None)
    assert got[1.5][0] == pytest.approx([0.5 * 101.5, -101.5])
    assert got[2.5][0] == pytest.approx([102.5, 0.0])
    assert got[3.5][0] == pytest.approx([102.9, -102.9])
    thrust, garbage = got[4.5]
    assert thrust == pytest.approx([104.5, -104.5]) and isinstance(garbage, bytes)
    assert got[5.5] == ([105.5, -105.5], None)


def test_a_fault_asked_for_at_run_time_sees_the_values_before_it():
    """With nothing configured the hooks do no fault work, yet they keep each signal's last
    clean value: a ``stuck`` asked for at run time holds the one before it began."""
    hook = ThrusterFaults("thrusters", [], np.random.default_rng(1))
    assert hook.thrust(0.0, {}, [100.0, -50.0]) == [100.0, -50.0]
    assert hook.thrust(0.02, {}, [120.0, -40.0]) == [120.0, -40.0]
    request = {"seq": 0, "fault": {"type": "stuck", "target": "right", "start": 0.04}}
    assert hook.thrust(0.04, {hook.inject_topic: request}, [130.0, -30.0]) == [130.0, -40.0]
    assert [e["event"] for e in hook.events] == ["start"]
    assert hook.thrust(0.06, {hook.inject_topic: request}, [140.0, -20.0]) == [140.0, -40.0]
    sensors = FaultSet("sensors", [], np.random.default_rng(2))
    assert sensors.apply(0.0, "position", (1, 2.5)) == (1.0, 2.5)
    sensors.add(Fault.from_config({"type": "stuck", "start": 0.1}, "position", "runtime"))
    sensors.update(0.1)
    assert sensors.apply(0.1, "position", (3.0, 4.0)) == (1.0, 2.5)
