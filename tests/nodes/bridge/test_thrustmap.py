"""Thrust maps: the shipped T200-like curve, dead band, asymmetric limits, inverse map."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from nodes.bridge.thrustmap import ThrustMap

T200 = ThrustMap.from_config({"map": "t200"})
SCALED = ThrustMap.from_config({"map": "t200", "scale": 30.0, "dead_band": 5.0})


def test_shipped_t200_shape():
    assert T200.neutral_setpoint("pwm") == 1500
    assert T200.neutral_setpoint("rpm") == 0
    assert T200.max_forward == pytest.approx(51.48)
    assert T200.max_reverse == pytest.approx(39.91)  # weaker in reverse, as a propeller is
    assert T200.setpoint(51.48) == 1900 and T200.setpoint(-39.91) == 1100


def test_dead_band_is_jumped_over():
    assert T200.setpoint(0.0) == 1500
    assert T200.setpoint(1e-6) == 1536  # the smallest forward thrust starts at the band's edge
    assert T200.setpoint(-1e-6) == 1464
    for pwm in range(1464, 1537):
        assert T200.thrust(pwm) == 0.0
    assert SCALED.setpoint(4.9) == 1500  # below the command dead band of 5 N
    assert 1536 < SCALED.setpoint(5.1) < 1545


def test_asymmetric_limits_clip_and_flag():
    m = ThrustMap.from_config(
        {"map": "t200", "scale": 30.0, "max_forward": 1500, "max_reverse": 900}
    )
    assert m.limit(2000.0) == (1500.0, True)
    assert m.limit(-2000.0) == (-900.0, True)
    assert m.limit(-899.0) == (-899.0, False)
    assert m.plant_limits() == (-900.0, 1500.0)
    assert m.setpoint(-5000.0) == m.setpoint(-900.0)


def test_reversed_thruster_mirrors_setpoint_and_limits():
    m = ThrustMap.from_config({"map": "t200", "reversed": True})
    assert m.setpoint(20.49) == T200.setpoint(-20.49)
    assert m.thrust(1750) == pytest.approx(-20.49)
    assert m.plant_limits() == (-T200.max_forward, T200.max_reverse)


@given(st.floats(-39.9 * 30, 51.4 * 30))
def test_inverse_map_recovers_thrust_to_setpoint_resolution(F):
    # one microsecond of pulse width is worth at most about 8 N at scale 30 (steepest row)
    assert SCALED.thrust(SCALED.setpoint(F, "pwm"), "pwm") == pytest.approx(
        0.0 if abs(F) < 5.0 else F, abs=8.0
    )
    assert SCALED.thrust(SCALED.setpoint(F, "rpm"), "rpm") == pytest.approx(
        0.0 if abs(F) < 5.0 else F, abs=4.0
    )


def test_inline_table_and_its_checks():
    rows = [[-10, 1100, -1000], [0, 1480, -100], [0, 1520, 100], [12, 1900, 1000]]
    m = ThrustMap.from_config({"table": rows})
    assert m.setpoint(6.0) == 1710
    with pytest.raises(ValueError, match="must not decrease"):
        ThrustMap.from_rows([[-10, 1100, -1000], [0, 1480, -100], [12, 1400, 1000]])
    with pytest.raises(ValueError, match="zero thrust"):
        ThrustMap.from_rows([[-10, 1100, -1000], [-1, 1480, -100], [12, 1900, 1000]])
    with pytest.raises(ValueError, match=r"(?i)no such file"):
        ThrustMap.from_config({"map": "/nonexistent/map.yaml"})
