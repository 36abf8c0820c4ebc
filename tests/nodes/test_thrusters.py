"""Thruster allocation, saturation and lag."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from nodes.math import thrusters as thr

P = thr.ThrusterParams(thrust_max=1500.0, arm=0.6, time_constant=0.2)


@given(st.floats(-3000, 3000), st.floats(-1800, 1800), st.sampled_from([1.0, -1.0]))
def test_allocation_inverts_forces_to_tau(tau_u, tau_r, sign):
    p = thr.ThrusterParams(yaw_sign=sign)
    F_l, F_r = thr.allocate(tau_u, tau_r, p)
    assert thr.forces_to_tau(F_l, F_r, p) == pytest.approx((tau_u, tau_r), abs=1e-9)


def test_sign_convention():
    F_l, F_r = thr.allocate(0.0, 600.0, P)
    assert F_r == pytest.approx(500.0) and F_l == pytest.approx(-500.0)
    assert thr.forces_to_tau(1000.0, 200.0, P) == pytest.approx((1200.0, 0.6 * (200.0 - 1000.0)))


def test_saturation_flags_and_clipping():
    state = thr.ThrusterState()
    F_l, F_r = thr.allocate(3000.0, 900.0, P)  # F_l = 750, F_r = 2250
    p0 = thr.ThrusterParams(time_constant=0.0)
    _, out = thr.step(state, F_l, F_r, 0.02, p0)
    assert (out.F_l, out.F_r) == (750.0, 1500.0)
    assert (out.saturated_l, out.saturated_r) == (False, True)
    assert out.tau_u == 2250.0 and out.tau_r == pytest.approx(0.6 * 750.0)
    _, out = thr.step(state, -5000.0, 10.0, 0.02, p0)
    assert (out.F_l, out.saturated_l, out.saturated_r) == (-1500.0, True, False)


def test_first_order_lag_step_response_and_rate_independence():
    s = thr.ThrusterState()
    for _ in range(10):
        s, out = thr.step(s, 1000.0, -1000.0, 0.02, P)
    assert out.F_l == pytest.approx(1000.0 * (1.0 - math.exp(-1.0)), rel=1e-12)
    assert out.F_r == pytest.approx(-1000.0 * (1.0 - math.exp(-1.0)), rel=1e-12)
    s2, out2 = thr.step(thr.ThrusterState(), 1000.0, -1000.0, 0.2, P)
    assert (out2.F_l, out2.F_r) == pytest.approx((out.F_l, out.F_r), rel=1e-12)
    assert s2 == thr.ThrusterState(out2.F_l, out2.F_r)
