"""Control laws (20), (24), (26), (28), (34): Lyapunov identities and analytic derivatives."""

import dataclasses
import math

import numpy as np
import pytest

from nodes.math import control as ctl
from nodes.math.model import SireneParams, derivatives

P = SireneParams()
TH = ctl.theta(P)
VC = (0.5 * math.cos(math.pi / 4), 0.5 * math.sin(math.pi / 4))
G0 = (0.0,) * 11


def _nav(rng, target, current=VC, current_dot=(0.0, 0.0)):
    """A random state 5..30 m from the target with the given current estimate."""
    d = rng.uniform(5.0, 30.0)
    a = rng.uniform(-math.pi, math.pi)
    return ctl.NavInput(
        x=target.x + d * math.cos(a),
        y=target.y + d * math.sin(a),
        psi=rng.uniform(-math.pi, math.pi),
        u_r=rng.uniform(-0.5, 1.2),
        v_r=rng.uniform(-0.3, 0.3),
        r=rng.uniform(-0.2, 0.2),
        vcx_hat=current[0],
        vcy_hat=current[1],
        vcx_hat_dot=current_dot[0],
        vcy_hat_dot=current_dot[1],
        phi_c_hat=math.atan2(current[1], current[0]),
    )


def _alphas(nav, target, gains, current=None):
    kin = ctl.kinematics(nav, target, gains, current)
    a1, a1_dot = ctl.alpha1(kin, target, gains)
    a2 = ctl.alpha2(kin, nav.v_r, target, gains)
    return kin, a1, a1_dot, a2


# --- closed loop of the model with the continuous-time controller (test harness) -------------


def _rhs(X, target, gains, vc_true, obs_gains, adapt):
    """d/dt of [vehicle(6), observer x^, y^, v^cx, v^cy (4), Theta^ (11)]."""
    x, y, psi, u, v, r = X[:6]
    xh, yh, vxh, vyh = X[6:10]
    th = tuple(X[10:21])
    k = obs_gains
    vxd = k[1] * (x - xh) if k else 0.0
    vyd = k[3] * (y - yh) if k else 0.0
    nav = ctl.NavInput(x, y, psi, u, v, r, vxh, vyh, vxd, vyd, math.atan2(vyh, vxh))
    out = ctl.control(nav, target, ctl.ControllerState(th), gains)
    dv = derivatives((x, y, psi, u, v, r), out.tau_u, out.tau_r, *vc_true, P)
    if k:
        c, s = math.cos(psi), math.sin(psi)
        dobs = [
            u * c - v * s + vxh + k[0] * (x - xh),
            u * s + v * c + vyh + k[2] * (y - yh),
            vxd,
            vyd,
        ]
    else:
        dobs = [0.0, 0.0, 0.0, 0.0]
    dth = ctl.theta_hat_dot(out.Q, gains) if adapt else G0
    return np.array([*dv, *dobs, *dth])


def _flow(X, h, *args):
    k1 = _rhs(X, *args)
    k2 = _rhs(X + h / 2 * k1, *args)
    k3 = _rhs(X + h / 2 * k2, *args)
    k4 = _rhs(X + h * k3, *args)
    return X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _state(nav, theta_hat=TH, observer=None):
    obs = observer if observer is not None else (nav.x, nav.y, nav.vcx_hat, nav.vcy_hat)
    return np.array([nav.x, nav.y, nav.psi, nav.u_r, nav.v_r, nav.r, *obs, *theta_hat])


def _nav_of(X, obs_gains=None):
    x, y, psi, u, v, r, xh, yh, vxh, vyh = X[:10]
    vxd = obs_gains[1] * (x - xh) if obs_gains else 0.0
    vyd = obs_gains[3] * (y - yh) if obs_gains else 0.0
    return ctl.NavInput(x, y, psi, u, v, r, vxh, vyh, vxd, vyd, math.atan2(vyh, vxh))


def _V_dyn(X, target, gains):
    nav = _nav_of(X)
    kin, a1, _, a2 = _alphas(nav, target, gains)
    return (
        0.5 * kin.beta**2
        + 0.5 * P.m_u * (nav.u_r - a1) ** 2
        + 0.5 * P.m_r * (nav.r - a2.alpha2) ** 2
    )


# --- tests ------------------------------------------------------------------------------------


def test_rates_4_match_finite_difference_of_3_along_1(rng):
    """(4) with a moving target against a difference of the transformation (3) along (1)."""
    h = 1e-6
    for _ in range(100):
        xd, yd, xdd, ydd = rng.uniform(-20, 20), rng.uniform(-20, 20), *rng.uniform(-1, 1, 2)
        tg = ctl.Target(xd, yd, False)
        nav = _nav(rng, tg)
        vcx, vcy = rng.uniform(-0.5, 0.5, 2)
        e, b = ctl.e_beta(nav.x, nav.y, nav.psi, xd, yd)
        e_dot, b_dot = ctl.kinematic_rates(
            e, b, nav.psi, nav.u_r, nav.v_r, nav.r, vcx, vcy, xdd, ydd, 1.0 / e
        )
        dx, dy, dpsi = derivatives(
            (nav.x, nav.y, nav.psi, nav.u_r, nav.v_r, nav.r), 0, 0, vcx, vcy, P
        )[:3]

        def at(s, nav=nav, dx=dx, dy=dy, dpsi=dpsi, xd=xd, yd=yd, xdd=xdd, ydd=ydd):
            return ctl.e_beta(
                nav.x + s * dx, nav.y + s * dy, nav.psi + s * dpsi, xd + s * xdd, yd + s * ydd
            )

        (e1, b1), (e2, b2) = at(h), at(-h)
        assert (e1 - e2) / (2 * h) == pytest.approx(e_dot, abs=1e-6)
        assert math.remainder(b1 - b2, math.tau) / (2 * h) == pytest.approx(b_dot, abs=1e-6)


def test_lyapunov_8_under_kinematic_law_5(rng):
    """With u_r = (5a), r = (5b) and the true current, d/dt(beta^2/2) = -k2 beta^2."""
    gains = ctl.Gains(V_gamma=0.0)
    h = 1e-6
    for _ in range(100):
        tg = ctl.Target(*rng.uniform(-10, 10, 2), True)
        nav = _nav(rng, tg)
        kin, a1, _, a2 = _alphas(nav, tg, gains)
        nav = dataclasses.replace(nav, u_r=a1, r=a2.alpha2)
        dx, dy, dpsi = derivatives((nav.x, nav.y, nav.psi, nav.u_r, nav.v_r, nav.r), 0, 0, *VC, P)[
            :3
        ]
        b1 = ctl.e_beta(nav.x + h * dx, nav.y + h * dy, nav.psi + h * dpsi, kin.x_d, kin.y_d)[1]
        b2 = ctl.e_beta(nav.x - h * dx, nav.y - h * dy, nav.psi - h * dpsi, kin.x_d, kin.y_d)[1]
        b_dot = math.remainder(b1 - b2, math.tau) / (2 * h)
        assert kin.beta * b_dot == pytest.approx(-gains.k2 * kin.beta**2, abs=1e-6)


@pytest.mark.parametrize("final", [True, False])
@pytest.mark.parametrize("sat", [False, True])
def test_adaptive_26_equals_backstepping_24_with_exact_theta(rng, final, sat):
    extra = {"e_sat": 5.0, "beta_sat": 0.5} if sat else {}
    gains = ctl.Gains(Gamma=G0, **extra)
    for _ in range(200):
        tg = ctl.Target(*rng.uniform(-10, 10, 2), final)
        nav = _nav(rng, tg, tuple(rng.uniform(-0.4, 0.4, 2)), tuple(rng.uniform(-0.1, 0.1, 2)))
        out = ctl.control(nav, tg, ctl.ControllerState(TH), gains)
        kin = ctl.kinematics(nav, tg, gains)
        want = ctl.tau_backstepping(nav, kin, tg, gains, P)
        assert (out.tau_u, out.tau_r) == pytest.approx(want, rel=1e-9, abs=1e-9)
        assert ctl.update(ctl.ControllerState(TH), out.Q, 0.04, gains).theta_hat == TH


def test_printed_26b_signs_would_break_the_equality(rng):
    """The printed (26b) has +th10, +th11: that differs from (24) wherever v_r cos(beta) != 0."""
    gains = ctl.Gains(Gamma=G0)
    tg = ctl.Target(0.0, 0.0, True)
    nav = dataclasses.replace(_nav(rng, tg), v_r=0.2)
    out = ctl.control(nav, tg, ctl.ControllerState(TH), gains)
    kin = ctl.kinematics(nav, tg, gains)
    iec = kin.inv_e * math.cos(kin.beta)
    printed = out.tau_r + 2 * TH[9] * nav.v_r * iec + 2 * TH[10] * abs(nav.v_r) * nav.v_r * iec
    want = ctl.tau_backstepping(nav, kin, tg, gains, P)[1]
    assert out.tau_r == pytest.approx(want, rel=1e-9)
    assert abs(printed - want) > 1.0


def _vdot_numeric(X, h, target, gains, vc_true, obs_gains=None, adapt=False, extra=None):
    args = (target, gains, vc_true, obs_gains, adapt)
    Xp, Xm = _flow(X, h, *args), _flow(X, -h, *args)
    f = extra or (lambda Z: _V_dyn(Z, target, gains))
    return (f(Xp) - f(Xm)) / (2 * h)


def test_V_dyn_23_derivative_along_closed_loop_exact_parameters(rng):
    """Exact Theta and current: V_dyn' = -k2 beta^2 - k3 z1^2 - k4 z2^2 (w_beta = 0)."""
    gains = ctl.Gains(Gamma=G0)
    for _ in range(15):
        tg = ctl.Target(*rng.uniform(-10, 10, 2), True)
        nav = _nav(rng, tg)
        X = _state(nav)
        out = ctl.control(nav, tg, ctl.ControllerState(TH), gains)
        want = -gains.k2 * out.beta**2 - gains.k3 * out.z1**2 - gains.k4 * out.z2**2
        got = _vdot_numeric(X, 1e-3, tg, gains, VC)
        assert got == pytest.approx(want, rel=1e-5, abs=1e-6)
        assert want < -1e-3  # a real, non-trivial decrease


def test_V_dyn_with_wrong_current_estimate_and_w_beta_22(rng):
    """Frozen wrong estimate: V_dyn' = -k2 b^2 - k3 z1^2 - k4 z2^2 + b w_beta + mismatch.

    The mismatch m_u z1 (alpha1_dot^ - alpha1_dot) + m_r z2 (alpha2_dot^ - alpha2_dot) is the
    difference between the derivative the law computes with the estimate and the true one; w_beta
    is (22), and equals the true beta_dot minus its closed-loop value -k2 b + (sin b/e) z1 - z2.
    """
    gains = ctl.Gains(Gamma=G0, V_gamma=0.0)
    est = (0.1, 0.3)
    for _ in range(15):
        tg = ctl.Target(*rng.uniform(-10, 10, 2), True)
        nav = _nav(rng, tg, current=est)
        X = _state(nav)
        kin, a1, a1d_hat, a2 = _alphas(nav, tg, gains)
        kin_t, _, a1d_true, a2_t = _alphas(nav, tg, gains, current=VC)
        z1, z2 = nav.u_r - a1, nav.r - a2.alpha2
        wb = ctl.w_beta(kin, nav.psi, *VC)
        beta_dot_true = kin_t.beta_dot
        assert beta_dot_true == pytest.approx(
            -gains.k2 * kin.beta + math.sin(kin.beta) * kin.inv_e * z1 - z2 + wb, abs=1e-10
        )
        # alpha2b_dot's v_r_dot term is the same in both, so only alpha2a_dot and rho differ
        d2 = a2.alpha2a_dot - a2_t.alpha2a_dot + nav.v_r * (a2.rho - a2_t.rho)
        want = (
            -gains.k2 * kin.beta**2
            - gains.k3 * z1**2
            - gains.k4 * z2**2
            + kin.beta * wb
            + P.m_u * z1 * (a1d_hat - a1d_true)
            + P.m_r * z2 * d2
        )
        got = _vdot_numeric(X, 1e-3, tg, gains, VC)
        assert got == pytest.approx(want, rel=1e-5, abs=1e-6)
        assert abs(kin.beta * wb) > 1e-4


def test_V_adp_25_derivative_with_adaptation_28(rng):
    """Theta^ 50 % off and adapting: V_adp' = -k2 b^2 - k3 z1^2 - k4 z2^2 (exact current)."""
    gains = ctl.Gains()
    theta0 = tuple(1.5 * t for t in TH)
    tg = ctl.Target(0.0, 0.0, True)

    def V_adp(Z):
        th = Z[10:21]
        return _V_dyn(Z, tg, gains) + 0.5 * sum(
            (t - h) ** 2 / g for t, h, g in zip(TH, th, gains.Gamma, strict=True)
        )

    for _ in range(10):
        nav = _nav(rng, tg)
        X = _state(nav, theta0)
        out = ctl.control(nav, tg, ctl.ControllerState(theta0), gains)
        want = -gains.k2 * out.beta**2 - gains.k3 * out.z1**2 - gains.k4 * out.z2**2
        got = _vdot_numeric(X, 1e-3, tg, gains, VC, adapt=True, extra=V_adp)
        assert got == pytest.approx(want, rel=1e-5, abs=1e-6)


@pytest.mark.parametrize("final", [True, False])
def test_alpha_dot_analytic_vs_finite_difference_along_trajectory(rng, final):
    """Noiseless closed loop with the observer running: alpha1_dot, alpha2_dot vs differences.

    The observer's v^_c moves (it starts wrong), so the chain rule runs through V^_c, phi^_c,
    gamma = f(V^_c) and the moving target point; e and beta are propagated with the true current.
    """
    gains = ctl.Gains(Gamma=G0)
    obs_gains = (1.0, 0.25, 1.0, 0.25)
    tg = ctl.Target(0.0, 0.0, final)
    h = 1e-3
    for _ in range(6):
        nav = _nav(rng, tg, current=(0.05, -0.1))
        X = _state(nav, observer=(nav.x + 1.0, nav.y - 0.5, 0.05, -0.1))
        args = (tg, gains, VC, obs_gains, False)
        for _ in range(200):  # let it run a little first
            X = _flow(X, 0.01, *args)
        Xp, Xm = _flow(X, h, *args), _flow(X, -h, *args)
        navs = [_nav_of(Z, obs_gains) for Z in (Xp, Xm, X)]
        al = [_alphas(n, tg, gains) for n in navs]
        fd1 = (al[0][1] - al[1][1]) / (2 * h)
        fd2 = (al[0][3].alpha2 - al[1][3].alpha2) / (2 * h)
        nav0 = navs[2]
        kin, _, a1_dot, a2 = _alphas(nav0, tg, gains, current=VC)
        out = ctl.control(nav0, tg, ctl.ControllerState(TH), gains)
        v_dot = derivatives(tuple(X[:6]), out.tau_u, out.tau_r, *VC, P)[4]
        a2_dot = a2.alpha2a_dot - v_dot * kin.inv_e * math.cos(kin.beta) + nav0.v_r * a2.rho
        assert a1_dot == pytest.approx(fd1, rel=1e-5, abs=1e-8)
        assert a2_dot == pytest.approx(fd2, rel=1e-5, abs=1e-8)
        assert abs(nav0.vcx_hat_dot) + abs(nav0.vcy_hat_dot) > 1e-3  # the estimate is moving


def test_remark4_gamma_and_smooth_target_point_near_zero_current():
    gains = ctl.Gains()
    assert ctl.gamma_f(0.0, gains) == (0.0, pytest.approx(15.0 / 0.05))
    assert ctl.gamma_f(0.5, gains)[0] == pytest.approx(15.0, rel=1e-6)
    tg = ctl.Target(3.0, 4.0, True)
    pts = []
    for V in (0.0, (1e-3 - 1e-9) * 0.05, (1e-3 + 1e-9) * 0.05):
        nav = ctl.NavInput(0, 0, 0, 0, 0, 0, V, 0.0, 0.01, 0.02)
        pts.append(ctl.target_point(nav, tg, gains))
    assert pts[0][:2] == (3.0, 4.0)
    assert pts[1] == pytest.approx(pts[2], rel=1e-6, abs=1e-6)  # series and closed form agree
    # constant gamma: the target point is gamma behind p along the current, as in (21)
    g = ctl.Gains(V_gamma=0.0)
    nav = ctl.NavInput(0, 0, 0, 0, 0, 0, 0.0, 0.2, 0, 0, math.pi / 2)
    assert ctl.target_point(nav, tg, g)[:2] == pytest.approx((3.0, 4.0 - 15.0))


def test_remark2_inverse_distance():
    assert ctl.inv_e(2.0, -1.0, 0.5) == (0.5, 0.25)
    assert ctl.inv_e(0.1, -1.0, 0.5) == (2.0, 0.0)


def test_projection_keeps_theta_in_box():
    lo, hi = ctl.theta_bounds(TH, 2.0)
    assert all(a < b for a, b in zip(lo, hi, strict=True))
    gains = ctl.Gains(theta_min=lo, theta_max=hi)
    big = tuple(1e9 for _ in TH)
    th = ctl.update(ctl.ControllerState(TH), big, 1.0, gains).theta_hat
    assert th == hi
    th = ctl.update(ctl.ControllerState(TH), tuple(-b for b in big), 1.0, gains).theta_hat
    assert th == lo


def test_check_conditions_flags_the_papers_gains_at_half_a_knot_current():
    paper = ctl.Gains(V_gamma=0.0)
    warn = ctl.check_conditions(P, paper, 0.5)
    assert any("k1 > 2 Vc/gamma" in w for w in warn), warn
    assert ctl.check_conditions(P, paper, 0.2) == []
    # the Sirene-class set meets d_vr/m_u > k1 and (33) for the way-point runs
    for U_d in (0.5, 1.0):
        wp = ctl.Gains(k2=1.8, k3=1e3, U_d=U_d)
        assert ctl.check_conditions(P, wp, 0.2, epsilon_min=5.0) == []
    slow = ctl.Gains(k2=1.8, U_d=0.1)
    assert any("U_d > Vc" in w for w in ctl.check_conditions(P, slow, 0.2, epsilon_min=5.0))
    stiff = ctl.Gains(k1=0.5)
    assert any("d_vr/m_u > k1" in w for w in ctl.check_conditions(P, stiff, 0.0))
