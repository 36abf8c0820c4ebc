"""Vehicle model (1)-(2): RK4 against the derivative, equilibria, parameters."""

import math

import pytest

from nodes.math.model import SireneParams, derivatives, rk4_step, steady_surge

P = SireneParams()


def _rk4_reference(state, tau_u, tau_r, vcx, vcy, dt):
    def add(a, b, h):
        return tuple(x + h * y for x, y in zip(a, b, strict=True))

    k1 = derivatives(state, tau_u, tau_r, vcx, vcy, P)
    k2 = derivatives(add(state, k1, dt / 2), tau_u, tau_r, vcx, vcy, P)
    k3 = derivatives(add(state, k2, dt / 2), tau_u, tau_r, vcx, vcy, P)
    k4 = derivatives(add(state, k3, dt), tau_u, tau_r, vcx, vcy, P)
    return tuple(
        s + dt / 6 * (a + 2 * b + 2 * c + d)
        for s, a, b, c, d in zip(state, k1, k2, k3, k4, strict=True)
    )


def test_derived_masses_and_damping():
    assert (P.m_u, P.m_v, P.m_r, P.m_uv) == (5500.0, 7500.0, 8700.0, -2000.0)
    assert P.d_ur(-2.0) == pytest.approx(100.0 + 1450.0 * 2.0)
    assert P.d_vr(0.5) == pytest.approx(1500.0 + 4500.0 * 0.5)
    assert P.d_r(-0.1) == pytest.approx(1500.0 + 800.0)


def test_inlined_rk4_matches_derivatives(rng):
    for _ in range(50):
        state = tuple(rng.uniform(-2, 2, 6))
        tau_u, tau_r, vcx, vcy = (
            rng.uniform(-1500, 1500),
            rng.uniform(-900, 900),
            *rng.uniform(-1, 1, 2),
        )
        got = rk4_step(state, tau_u, tau_r, vcx, vcy, P, 0.01)
        want = _rk4_reference(state, tau_u, tau_r, vcx, vcy, 0.01)
        assert got == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_derivatives_hand_values():
    d = derivatives((1.0, 2.0, math.pi / 2, 1.0, 0.5, 0.1), 2000.0, 300.0, 0.2, -0.1, P)
    assert d[0] == pytest.approx(-0.5 + 0.2)
    assert d[1] == pytest.approx(1.0 - 0.1)
    assert d[2] == pytest.approx(0.1)
    assert d[3] == pytest.approx((2000.0 + 7500.0 * 0.05 - (100.0 + 1450.0) * 1.0) / 5500.0)
    assert d[4] == pytest.approx((-5500.0 * 0.1 - (1500.0 + 4500.0 * 0.5) * 0.5) / 7500.0)
    assert d[5] == pytest.approx((300.0 - 2000.0 * 0.5 - (1500.0 + 800.0) * 0.1) / 8700.0)


@pytest.mark.parametrize("tau_u", [300.0, 1000.0, 2500.0, -800.0])
def test_steady_surge_is_root_of_damping_balance(tau_u):
    u_ss = steady_surge(tau_u, P)
    assert P.d_ur(u_ss) * u_ss == pytest.approx(tau_u, rel=1e-12)
    state = (0.0, 0.0, 0.3, 0.0, 0.0, 0.0)
    for _ in range(round(300.0 / 0.05)):
        state = rk4_step(state, tau_u, 0.0, 0.0, 0.0, P, 0.05)
    assert state[3] == pytest.approx(u_ss, rel=1e-6)
    assert state[4] == pytest.approx(0.0, abs=1e-12)
    assert state[2] == pytest.approx(0.3, abs=1e-12)
    assert state[0] / state[1] == pytest.approx(1.0 / math.tan(0.3), rel=1e-3)


def test_drifts_with_the_current_at_zero_thrust():
    vcx, vcy = 0.3, -0.2
    state = (1.0, 2.0, 0.7, 0.0, 0.0, 0.0)
    for _ in range(1000):
        state = rk4_step(state, 0.0, 0.0, vcx, vcy, P, 0.1)
    assert state == pytest.approx((1.0 + 30.0, 2.0 - 20.0, 0.7, 0.0, 0.0, 0.0), abs=1e-9)


def test_unforced_relative_motion_decays():
    state = (0.0, 0.0, 0.0, 1.0, 0.5, 0.2)
    for _ in range(4000):
        state = rk4_step(state, 0.0, 0.0, 0.0, 0.0, P, 0.25)
    # the slowest mode is linear surge damping, -X_u / m_u = 0.018 1/s
    assert max(abs(s) for s in state[3:]) < 1e-5
    assert abs(state[3]) > 1e-12


def test_params_dict_roundtrip_and_unknown_key():
    p = SireneParams.from_dict({"m": 4200, "N_rr": -7000})
    assert p.m == 4200.0 and p.N_rr == -7000.0
    assert SireneParams.from_dict(p.to_dict()) == p
    with pytest.raises(ValueError, match="Y_vvv"):
        SireneParams.from_dict({"Y_vvv": 1.0})
