"""Current observer (18)-(19): error dynamics, sampled fixes, V_c and continuous phi_c."""

import itertools
import math

import numpy as np
import pytest

from nodes.math import observer as obs


def _expm2(A, t):
    """Matrix exponential by scaling and squaring of a Taylor series (A may be defective)."""
    M = A * t / 2.0**10
    term = np.eye(2)
    out = np.eye(2)
    for k in range(1, 20):
        term = term @ M / k
        out = out + term
    for _ in range(10):
        out = out @ out
    return out


def test_characteristic_polynomial_and_hurwitz():
    assert obs.characteristic_polynomial(1.0, 0.25) == (1.0, 1.0, 0.25)
    A = obs.error_matrix(1.0, 0.25)
    assert np.poly(A) == pytest.approx([1.0, 1.0, 0.25])
    assert obs.is_hurwitz(1.0, 1.0) and obs.is_hurwitz(1.0, 0.25)
    assert not obs.is_hurwitz(-1.0, 1.0) and not obs.is_hurwitz(1.0, -0.1)
    assert obs.sampled_is_stable(1.0, 1.0, 0.02, 0.1)
    assert not obs.sampled_is_stable(30.0, 200.0, 0.02, 0.1)


@pytest.mark.parametrize(("k1", "k2"), [(1.0, 1.0), (1.0, 0.25), (2.0, 0.5)])
def test_error_follows_analytic_solution(k1, k2):
    """Fix at every update, small dt: (x~, v~_c) = expm(A t) (x~0, v~0) of (18)."""
    vcx, vcy = 0.4, -0.3
    g = obs.ObserverGains(k1, k2, k1, k2)
    o = obs.CurrentObserver(g, x_hat=2.0, y_hat=-1.0, initialised=True)
    dt = 1e-4
    x, y, psi = 0.0, 0.0, 0.0
    A = obs.error_matrix(k1, k2)
    e0x = np.array([x - o.x_hat, vcx - o.vcx_hat])
    e0y = np.array([y - o.y_hat, vcy - o.vcy_hat])
    worst = 0.0
    for k in range(1, 100001):
        t_prev = (k - 1) * dt
        u_r, v_r, r = 0.8, 0.1 * math.sin(t_prev), 0.05
        o.update(x, y, u_r, v_r, psi, dt)
        # exact truth over the same interval (same held u_r, v_r, psi as the observer sees)
        x += dt * (u_r * math.cos(psi) - v_r * math.sin(psi) + vcx)
        y += dt * (u_r * math.sin(psi) + v_r * math.cos(psi) + vcy)
        psi += dt * r
        if k % 5000 == 0:
            M = _expm2(A, k * dt)
            ex, ey = M @ e0x, M @ e0y
            err = max(
                abs(x - o.x_hat - ex[0]),
                abs(vcx - o.vcx_hat - ex[1]),
                abs(y - o.y_hat - ey[0]),
                abs(vcy - o.vcy_hat - ey[1]),
            )
            worst = max(worst, err)
    assert worst < 2e-3
    # the error has moved far from its start, so the comparison above is not trivial
    assert abs(x - o.x_hat) < 0.5 * abs(e0x[0]) and abs(o.vcx_hat) > 0.1


def test_sampled_fixes_converge_to_current():
    """10 Hz fixes, 50 Hz updates with faster u_r, v_r, psi: V^_c -> V_c, phi^_c -> phi_c."""
    Vc, phic = 0.5, math.pi / 4
    vcx, vcy = Vc * math.cos(phic), Vc * math.sin(phic)
    o = obs.CurrentObserver(obs.ObserverGains())
    x = y = psi = 0.0
    dt = 0.02
    for k in range(5000):
        t = k * dt
        u_r, v_r, r = 0.5 + 0.2 * math.sin(0.1 * t), 0.05 * math.cos(0.2 * t), 0.02
        fix = (x, y) if k % 5 == 0 else (None, None)
        out = o.update(*fix, u_r, v_r, psi, dt)
        x += dt * (u_r * math.cos(psi) - v_r * math.sin(psi) + vcx)
        y += dt * (u_r * math.sin(psi) + v_r * math.cos(psi) + vcy)
        psi += dt * r
    assert out.V_c_hat == pytest.approx(Vc, rel=1e-3)
    assert out.phi_c_hat == pytest.approx(phic, abs=1e-3)


def test_phi_c_is_continuous_across_pi():
    phi = 0.0
    seq = []
    for k in range(400):
        a = 0.05 * k  # the true direction winds up twice around
        phi = obs.phi_c(math.cos(a), math.sin(a), phi)
        seq.append(phi)
    assert seq[-1] == pytest.approx(0.05 * 399)
    assert max(abs(b - a) for a, b in itertools.pairwise(seq)) < 0.051
    assert obs.phi_c(0.0, 0.0, 1.234) == 1.234


def test_V_c_dot_and_phi_c_dot_match_finite_difference():
    """The analytic d/dt of V^_c and phi^_c from (18b)/(19b) along an observer run."""
    o = obs.CurrentObserver(obs.ObserverGains(1.0, 0.25, 1.0, 0.25), initialised=True)
    o.vcx_hat, o.vcy_hat = -0.2, 0.1
    o.phi_c_hat = math.atan2(0.1, -0.2)
    dt = 1e-5
    out0 = o.update(3.0, -2.0, 0.3, 0.0, 0.4, dt)
    out1 = o.update(None, None, 0.3, 0.0, 0.4, dt)
    out2 = o.update(None, None, 0.3, 0.0, 0.4, dt)
    assert (out2.V_c_hat - out0.V_c_hat) / (2 * dt) == pytest.approx(out1.V_c_hat_dot, rel=1e-4)
    assert (out2.phi_c_hat - out0.phi_c_hat) / (2 * dt) == pytest.approx(
        out1.phi_c_hat_dot, rel=1e-4
    )
    assert out1.vcx_hat_dot == pytest.approx(0.25 * out1.x_tilde)


def test_current_terms_equal_chain_rule_through_V_c_and_phi_c(rng):
    """d/dt V^_c cos(psi - phi^_c) via (V^_c, phi^_c) equals the Cartesian form the law uses."""
    for _ in range(50):
        vx, vy, vxd, vyd = rng.uniform(-1, 1, 4)
        psi, r = rng.uniform(-4, 4), rng.uniform(-0.5, 0.5)
        V, ph = obs.V_c(vx, vy), obs.phi_c(vx, vy, 0.0)
        Vd, phd = obs.V_c_dot(vx, vy, vxd, vyd), obs.phi_c_dot(vx, vy, vxd, vyd)
        polar_par = Vd * math.cos(psi - ph) - V * math.sin(psi - ph) * (r - phd)
        polar_perp = Vd * math.sin(psi - ph) + V * math.cos(psi - ph) * (r - phd)
        cart_perp = vx * math.sin(psi) - vy * math.cos(psi)
        cart_par = vx * math.cos(psi) + vy * math.sin(psi)
        cart_par_dot = vxd * math.cos(psi) + vyd * math.sin(psi) - r * cart_perp
        cart_perp_dot = vxd * math.sin(psi) - vyd * math.cos(psi) + r * cart_par
        assert polar_par == pytest.approx(cart_par_dot, abs=1e-12)
        assert polar_perp == pytest.approx(cart_perp_dot, abs=1e-12)


def test_smoother_passes_constant_current_and_gives_its_derivative():
    o = obs.CurrentObserver(obs.ObserverGains(), vcx_hat=0.3, vcy_hat=-0.1, initialised=True)
    s = obs.CurrentSmoother(omega=0.1)
    out = o.output()
    for _ in range(20000):
        vals = s.update(out, 0.02)
    assert vals == pytest.approx((0.3, -0.1, 0.0, 0.0), abs=1e-6)
    # its derivative output is its own state: compare with a difference of its output
    s2 = obs.CurrentSmoother(omega=0.1)
    a = s2.update(out, 0.02)
    b = s2.update(out, 0.02)
    assert (b[0] - a[0]) / 0.02 == pytest.approx(b[2])
    assert obs.CurrentSmoother(omega=0.0).update(out, 0.02) == (0.3, -0.1, 0.0, 0.0)
