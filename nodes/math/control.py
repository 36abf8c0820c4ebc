"""Kinematic laws (20)/(34), backstepping (24) and the adaptive law (26)/(28).

Every symbol is the paper's. e and beta come from the coordinate transformation (3) towards the
point (x_d, y_d): in transit it is the way-point p_sigma, at the final point it is
p - gamma (cos phi^_c, sin phi^_c), (21)/(32). The current enters the laws only through

    c_par  := V^_c cos(psi - phi^_c) = v^_cx cos psi + v^_cy sin psi,
    c_perp := V^_c sin(psi - phi^_c) = v^_cx sin psi - v^_cy cos psi,

which are the same numbers written in Cartesian components: smooth at V^_c = 0, where phi^_c
and its derivative are not defined. Their derivatives follow from (18b)/(19b) and (1c).

alpha1_dot and alpha2_dot are the chain rule through e, beta, psi, v_r, v^_c (hence V^_c,
phi^_c, gamma and the moving target point) using (1), (2b), (4) and the observer; nothing is
differentiated numerically. Derived here rather than copied, the printed (26b) has two sign
slips: the theta_10 and theta_11 terms carry minus signs (see ``tau_r``); NOTES.md lists the
others.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from nodes.math.model import SireneParams

PAPER_GAMMA = (1e4, 1e4, 1e4, 1e3, 1e3, 2e3, 2e3, 2e3, 1e3, 1e2, 1e2)
"""Adaptation gains of Section 5: diag(10, 10, 10, 1, 1, 2, 2, 2, 1, 0.1, 0.1) x 1e3."""

THETA_NAMES = (
    "m_u",
    "m_v",
    "m_uv",
    "m_r",
    "X_u",
    "X_uu",
    "N_r",
    "N_rr",
    "m_r*m_u/m_v",
    "m_r*Y_v/m_v",
    "m_r*Y_vv/m_v",
)
"""The 11 entries of Theta (Section 3.5), in order."""


@dataclass(frozen=True)
class Gains:
    """Controller gains (SI units); defaults are the positioning set of Section 5.

    ``gamma`` is gamma_max of Remark 4, gamma = f(V^_c) = gamma_max tanh(V^_c / V_gamma)
    (f(0) = 0); ``V_gamma = 0`` keeps gamma constant as in (21). ``delta`` is the Remark 2
    distance below which 1/e is replaced by 1/delta. ``e_sat`` [m] and ``beta_sat`` [rad] are the
    Remark 1 saturations (``inf``: none). ``theta_min``/``theta_max`` bound the estimates
    (projection of (28)); ``None`` leaves them free.
    """

    k1: float = 0.04  # 1/s
    k2: float = 0.8  # 1/s
    k3: float = 2.0e3  # kg/s
    k4: float = 500.0  # kg m^2/s
    gamma: float = 15.0  # m
    V_gamma: float = 0.05  # m/s
    delta: float = 0.5  # m
    U_d: float = 0.5  # m/s, transit surge speed (34a)
    Gamma: tuple[float, ...] = PAPER_GAMMA
    e_sat: float = math.inf  # m
    beta_sat: float = math.inf  # rad
    theta_min: tuple[float, ...] | None = None
    theta_max: tuple[float, ...] | None = None


@dataclass(frozen=True)
class ControllerState:
    """The adaptive controller's only state: the parameter estimate Theta^ (11 entries)."""

    theta_hat: tuple[float, ...]


@dataclass(frozen=True)
class NavInput:
    """What the controller is given: the (estimated) vehicle state and the observer output."""

    x: float  # m
    y: float  # m
    psi: float  # rad
    u_r: float  # m/s
    v_r: float  # m/s
    r: float  # rad/s
    vcx_hat: float = 0.0  # m/s
    vcy_hat: float = 0.0  # m/s
    vcx_hat_dot: float = 0.0  # m/s^2, k_x2 x~ (18b)
    vcy_hat_dot: float = 0.0  # m/s^2, k_y2 y~ (19b)
    phi_c_hat: float = 0.0  # rad, only used when gamma is constant (V_gamma = 0)


@dataclass(frozen=True)
class Target:
    """The active point p_sigma and whether it is the last one (final positioning)."""

    x: float  # m
    y: float  # m
    final: bool


@dataclass(frozen=True)
class Kinematics:
    """Quantities of (3)-(4) at one instant, with the Remark 2 inverse distance."""

    e: float
    beta: float
    e_dot: float
    beta_dot: float
    inv_e: float  # 1/e, or 1/delta when e < delta (Remark 2)
    inv_e_dot: float
    gamma: float
    gamma_dot: float
    c_par: float
    c_perp: float
    c_par_dot: float
    c_perp_dot: float
    x_d: float
    y_d: float


@dataclass(frozen=True)
class Alpha2:
    """alpha2 = alpha2a + alpha2b with alpha2b = -(v_r/e) cos beta (Section 3.5).

    alpha2b_dot = -v_r_dot inv_e cos beta + v_r rho, rho = -inv_e_dot cos beta + inv_e sin beta
    beta_dot, i.e. (1/e)(e_dot/e cos beta + beta_dot sin beta) away from e = 0.
    """

    alpha2a: float
    alpha2a_dot: float
    alpha2b: float
    rho: float

    @property
    def alpha2(self) -> float:
        """The virtual yaw-rate law alpha2 = alpha2a + alpha2b."""
        return self.alpha2a + self.alpha2b


@dataclass(frozen=True)
class ControlOutput:
    """Forces and every intermediate signal the debug topic carries."""

    tau_u: float  # N
    tau_r: float  # N m
    e: float
    beta: float
    z1: float
    z2: float
    alpha1: float
    alpha2: float
    alpha1_dot: float
    alpha2a_dot: float
    x_d: float
    y_d: float
    gamma: float
    Q: tuple[float, ...] = field(default=())


def theta(params: SireneParams) -> tuple[float, ...]:
    """The true Theta of Section 3.5 for a parameter set (same order as ``THETA_NAMES``)."""
    p = params
    return (
        p.m_u,
        p.m_v,
        p.m_uv,
        p.m_r,
        p.X_u,
        p.X_uu,
        p.N_r,
        p.N_rr,
        p.m_r * p.m_u / p.m_v,
        p.m_r * p.Y_v / p.m_v,
        p.m_r * p.Y_vv / p.m_v,
    )


def theta_bounds(
    nominal: tuple[float, ...], factor: float = 4.0
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Box for the projection of (28): each estimate keeps its sign within a factor of nominal."""
    lo = tuple(min(t / factor, t * factor) for t in nominal)
    hi = tuple(max(t / factor, t * factor) for t in nominal)
    return lo, hi


def _tanh_over_s(s: float) -> tuple[float, float]:
    """T(s) = tanh(s)/s and T'(s)/s, with series near s = 0 (both are even and smooth)."""
    if s < 1e-3:
        s2 = s * s
        return 1.0 - s2 / 3.0, -2.0 / 3.0 + 8.0 * s2 / 15.0
    th = math.tanh(s)
    sech2 = 1.0 - th * th
    return th / s, (s * sech2 - th) / (s * s * s)


def gamma_f(V_c_hat: float, gains: Gains) -> tuple[float, float]:
    """Remark 4: gamma = f(V^_c) = gamma_max tanh(V^_c / V_gamma), f(0) = 0; returns (f, f').

    With V_gamma = 0 gamma is the constant of (21). f is linear near 0, so 2 V_c / gamma stays
    bounded (2 V_gamma / gamma_max at V_c -> 0) and k1 > 2 V_c / gamma of (7) can hold for small
    currents; a flatter f (e.g. quadratic) would break it there.
    """
    if gains.V_gamma <= 0.0:
        return gains.gamma, 0.0
    s = V_c_hat / gains.V_gamma
    th = math.tanh(s)
    return gains.gamma * th, gains.gamma * (1.0 - th * th) / gains.V_gamma


def target_point(
    nav: NavInput, target: Target, gains: Gains
) -> tuple[float, float, float, float, float, float]:
    """(x_d, y_d), its time derivative, gamma and gamma_dot, from (21)/(32) and Remark 4.

    Transit: (x_d, y_d) = p_sigma, fixed. Final: (x_d, y_d) = p - gamma (cos phi^_c, sin phi^_c)
    = p - g(V^_c) (v^_cx, v^_cy) with g(V) = f(V)/V, smooth at V = 0, whose derivative comes
    from (18b)/(19b).
    """
    if not target.final:
        return target.x, target.y, 0.0, 0.0, 0.0, 0.0
    vx, vy = nav.vcx_hat, nav.vcy_hat
    vx_dot, vy_dot = nav.vcx_hat_dot, nav.vcy_hat_dot
    V = math.hypot(vx, vy)
    V_dot = 0.0 if V == 0.0 else (vx * vx_dot + vy * vy_dot) / V
    if gains.V_gamma <= 0.0:
        gam = gains.gamma
        c, s = math.cos(nav.phi_c_hat), math.sin(nav.phi_c_hat)
        phi_dot = 0.0 if V == 0.0 else (vx * vy_dot - vy * vx_dot) / (V * V)
        x_d = target.x - gam * c
        y_d = target.y - gam * s
        return x_d, y_d, gam * s * phi_dot, -gam * c * phi_dot, gam, 0.0
    Vg = gains.V_gamma
    T, Tp_over_s = _tanh_over_s(V / Vg)
    g = gains.gamma * T / Vg
    g_dot = gains.gamma * Tp_over_s * (vx * vx_dot + vy * vy_dot) / (Vg * Vg * Vg)
    gam, gam_prime = gamma_f(V, gains)
    return (
        target.x - g * vx,
        target.y - g * vy,
        -(g_dot * vx + g * vx_dot),
        -(g_dot * vy + g * vy_dot),
        gam,
        gam_prime * V_dot,
    )


def e_beta(x: float, y: float, psi: float, x_d: float, y_d: float) -> tuple[float, float]:
    """Coordinate transformation (3): distance e [m] and bearing beta in (-pi, pi] [rad].

    x - x_d = -e cos(psi + beta), y - y_d = -e sin(psi + beta); the quadrant is chosen with
    atan2 as (3d) asks.
    """
    dx = x_d - x
    dy = y_d - y
    e = math.hypot(dx, dy)
    beta = math.remainder(math.atan2(dy, dx) - psi, math.tau)
    return e, beta


def inv_e(e: float, e_dot: float, delta: float) -> tuple[float, float]:
    """Remark 2: 1/e and its derivative, replaced by 1/delta (derivative 0) when e < delta."""
    if e >= delta and e > 0.0:
        ie = 1.0 / e
        return ie, -e_dot * ie * ie
    return 1.0 / delta, 0.0


def kinematic_rates(
    e: float,
    beta: float,
    psi: float,
    u_r: float,
    v_r: float,
    r: float,
    vcx: float,
    vcy: float,
    x_d_dot: float,
    y_d_dot: float,
    inv_e_value: float,
) -> tuple[float, float]:
    """(4a)-(4b) with a moving target point: (e_dot, beta_dot) for the current (vcx, vcy).

    e_dot = -u_r cos b - v_r sin b - V_c cos(b + psi - phi_c) + d_dot . (cos, sin)(psi + b),
    beta_dot = [u_r sin b - v_r cos b + V_c sin(b + psi - phi_c) + d_dot x (cos, sin)] / e - r,
    where d_dot = (x_d_dot, y_d_dot); with d_dot from (21) these are the paper's e^_dot and
    beta^_dot of Section 3.5. 1/e is ``inv_e_value`` (Remark 2).
    """
    lam = psi + beta
    cl, sl = math.cos(lam), math.sin(lam)
    cb, sb = math.cos(beta), math.sin(beta)
    e_dot = -u_r * cb - v_r * sb - (vcx * cl + vcy * sl) + (x_d_dot * cl + y_d_dot * sl)
    beta_dot = (
        inv_e_value * (u_r * sb - v_r * cb + (vcx * sl - vcy * cl) + (y_d_dot * cl - x_d_dot * sl))
        - r
    )
    return e_dot, beta_dot


def kinematics(
    nav: NavInput,
    target: Target,
    gains: Gains,
    current: tuple[float, float] | None = None,
) -> Kinematics:
    """Evaluate (3), (4), (21)/(32), Remark 2 and the current terms c_par, c_perp.

    e_dot and beta_dot are propagated with the estimated current (v^_cx, v^_cy), as the paper's
    e^_dot, beta^_dot; ``current`` overrides the current used for that propagation only (a test
    uses the true one to check the chain rule against a finite difference).
    """
    x_d, y_d, x_d_dot, y_d_dot, gam, gam_dot = target_point(nav, target, gains)
    e, beta = e_beta(nav.x, nav.y, nav.psi, x_d, y_d)
    vx, vy = (nav.vcx_hat, nav.vcy_hat) if current is None else current
    ie0 = 1.0 / max(e, gains.delta)
    e_dot, beta_dot = kinematic_rates(
        e, beta, nav.psi, nav.u_r, nav.v_r, nav.r, vx, vy, x_d_dot, y_d_dot, ie0
    )
    ie, ie_dot = inv_e(e, e_dot, gains.delta)
    cp, sp = math.cos(nav.psi), math.sin(nav.psi)
    c_par = nav.vcx_hat * cp + nav.vcy_hat * sp
    c_perp = nav.vcx_hat * sp - nav.vcy_hat * cp
    c_par_dot = nav.vcx_hat_dot * cp + nav.vcy_hat_dot * sp - nav.r * c_perp
    c_perp_dot = nav.vcx_hat_dot * sp - nav.vcy_hat_dot * cp + nav.r * c_par
    return Kinematics(
        e,
        beta,
        e_dot,
        beta_dot,
        ie,
        ie_dot,
        gam,
        gam_dot,
        c_par,
        c_perp,
        c_par_dot,
        c_perp_dot,
        x_d,
        y_d,
    )


def _sat(value: float, limit: float) -> tuple[float, float]:
    """Remark 1 smooth saturation limit tanh(value/limit) and its slope (identity for inf)."""
    if math.isinf(limit):
        return value, 1.0
    th = math.tanh(value / limit)
    return limit * th, 1.0 - th * th


def alpha1(kin: Kinematics, target: Target, gains: Gains) -> tuple[float, float]:
    """Virtual surge law and its derivative: (20a) at the final point, (34a) in transit.

    (20a): alpha1 = k1 (e - gamma) - V^_c cos(psi - phi^_c); with Remark 1 the k1 (e - gamma)
    term becomes k1 e_sat tanh((e - gamma)/e_sat). (34a): alpha1 = U_d, derivative 0.
    """
    if not target.final:
        return gains.U_d, 0.0
    q, slope = _sat(kin.e - kin.gamma, gains.e_sat)
    q_dot = slope * (kin.e_dot - kin.gamma_dot)
    return gains.k1 * q - kin.c_par, gains.k1 * q_dot - kin.c_par_dot


def alpha2(kin: Kinematics, v_r: float, target: Target, gains: Gains) -> Alpha2:
    """Virtual yaw-rate law (20b) at the final point, (34b) in transit, split as in (26).

    (20b): alpha2 = k1 (1 - gamma/e) sin b + (V^_c/e) sin(psi - phi^_c) cos b - (v_r/e) cos b
    + k2 b, i.e. it cancels the (sin b / e) alpha1 term of (4b); (34b) drops that term. Remark 1
    replaces k2 b by k2 beta_sat tanh(b/beta_sat), Remark 2 replaces 1/e by 1/delta near e = 0.
    """
    b = kin.beta
    cb, sb = math.cos(b), math.sin(b)
    ie, ie_dot = kin.inv_e, kin.inv_e_dot
    B, B_slope = _sat(b, gains.beta_sat)
    a = kin.c_perp * ie * cb + gains.k2 * B
    a_dot = (
        (kin.c_perp_dot * ie + kin.c_perp * ie_dot) * cb
        - kin.c_perp * ie * sb * kin.beta_dot
        + gains.k2 * B_slope * kin.beta_dot
    )
    if target.final:
        k1 = gains.k1
        if math.isinf(gains.e_sat):
            Qe = k1 * (1.0 - kin.gamma * ie)
            Qe_dot = -k1 * (kin.gamma_dot * ie + kin.gamma * ie_dot)
        else:
            q, slope = _sat(kin.e - kin.gamma, gains.e_sat)
            Qe = k1 * q * ie
            Qe_dot = k1 * (slope * (kin.e_dot - kin.gamma_dot) * ie + q * ie_dot)
        a += Qe * sb
        a_dot += Qe_dot * sb + Qe * cb * kin.beta_dot
    rho = -ie_dot * cb + ie * sb * kin.beta_dot
    return Alpha2(a, a_dot, -v_r * ie * cb, rho)


def z1(u_r: float, alpha1_value: float) -> float:
    """Surge backstepping error z1 := u_r - alpha1 (Section 3.4)."""
    return u_r - alpha1_value


def z2(r: float, alpha2_value: float) -> float:
    """Yaw-rate backstepping error z2 := r - alpha2 (Section 3.4)."""
    return r - alpha2_value


def tau_backstepping(
    nav: NavInput, kin: Kinematics, target: Target, gains: Gains, params: SireneParams
) -> tuple[float, float]:
    """Backstepping law (24) with known parameters; v_r_dot of alpha2b from (2b).

    (24a) tau_u = -m_v v_r r + d_ur u_r + m_u alpha1_dot - (sin b / e) b - k3 z1,
    (24b) tau_r = -m_uv u_r v_r + d_r r + m_r alpha2_dot + b - k4 z2.
    """
    u, v, r = nav.u_r, nav.v_r, nav.r
    a1, a1_dot = alpha1(kin, target, gains)
    a2 = alpha2(kin, v, target, gains)
    v_dot = -(params.m_u * u * r + params.d_vr(v) * v) / params.m_v
    a2_dot = a2.alpha2a_dot - v_dot * kin.inv_e * math.cos(kin.beta) + v * a2.rho
    b = kin.beta
    t_u = (
        -params.m_v * v * r
        + params.d_ur(u) * u
        + params.m_u * a1_dot
        - math.sin(b) * kin.inv_e * b
        - gains.k3 * z1(u, a1)
    )
    t_r = (
        -params.m_uv * u * v
        + params.d_r(r) * r
        + params.m_r * a2_dot
        + b
        - gains.k4 * z2(r, a2.alpha2)
    )
    return t_u, t_r


def tau_u(
    theta_hat: tuple[float, ...],
    nav: NavInput,
    kin: Kinematics,
    alpha1_value: float,
    alpha1_dot: float,
    gains: Gains,
) -> float:
    """Adaptive surge force (26a) [N].

    tau_u = -th2 v_r r - th5 u_r - th6 |u_r| u_r + th1 alpha1_dot - (sin b / e) b - k3 z1.
    """
    th = theta_hat
    u, v, r = nav.u_r, nav.v_r, nav.r
    b = kin.beta
    return (
        -th[1] * v * r
        - th[4] * u
        - th[5] * abs(u) * u
        + th[0] * alpha1_dot
        - math.sin(b) * kin.inv_e * b
        - gains.k3 * z1(u, alpha1_value)
    )


def tau_r(
    theta_hat: tuple[float, ...], nav: NavInput, kin: Kinematics, a2: Alpha2, gains: Gains
) -> float:
    """Adaptive yaw torque (26b) [N m], re-derived.

    m_r alpha2b_dot = -m_r v_r_dot (cos b)/e + m_r v_r rho and, by (2b),
    -m_r v_r_dot = th9 u_r r - th10 v_r - th11 |v_r| v_r (th10 = m_r Y_v/m_v, th11 =
    m_r Y_|v|v/m_v), so

    tau_r = -th3 u_r v_r - th7 r - th8 |r| r + th4 alpha2a_dot + th9 (u_r r/e) cos b
            - th10 (v_r/e) cos b - th11 |v_r| (v_r/e) cos b + th4 v_r rho + b - k4 z2.

    The printed (26b) has + on the th10 and th11 terms: sign slips.
    """
    th = theta_hat
    u, v, r = nav.u_r, nav.v_r, nav.r
    b = kin.beta
    iec = kin.inv_e * math.cos(b)
    return (
        -th[2] * u * v
        - th[6] * r
        - th[7] * abs(r) * r
        + th[3] * a2.alpha2a_dot
        + th[8] * u * r * iec
        - th[9] * v * iec
        - th[10] * abs(v) * v * iec
        + th[3] * v * a2.rho
        + b
        - gains.k4 * z2(r, a2.alpha2)
    )


def regressor(
    nav: NavInput, kin: Kinematics, alpha1_dot: float, a2: Alpha2, z1_value: float, z2_value: float
) -> tuple[float, ...]:
    """The vector Q of (27) (the paper's diagonal matrix), so that Theta^_dot = Gamma Q (28).

    Q = (-alpha1_dot z1, z1 v_r r, z2 u_r v_r, -z2 (alpha2a_dot + v_r rho), z1 u_r, z1 |u_r| u_r,
    z2 r, z2 |r| r, -u_r r z2 (cos b)/e, v_r z2 (cos b)/e, |v_r| v_r z2 (cos b)/e).
    """
    u, v, r = nav.u_r, nav.v_r, nav.r
    iec = kin.inv_e * math.cos(kin.beta)
    return (
        -alpha1_dot * z1_value,
        z1_value * v * r,
        z2_value * u * v,
        -z2_value * (a2.alpha2a_dot + v * a2.rho),
        z1_value * u,
        z1_value * abs(u) * u,
        z2_value * r,
        z2_value * abs(r) * r,
        -u * r * z2_value * iec,
        v * z2_value * iec,
        abs(v) * v * z2_value * iec,
    )


def control(nav: NavInput, target: Target, state: ControllerState, gains: Gains) -> ControlOutput:
    """One evaluation of the adaptive controller (26) with (20)/(34); Q for the update (28)."""
    kin = kinematics(nav, target, gains)
    a1, a1_dot = alpha1(kin, target, gains)
    a2 = alpha2(kin, nav.v_r, target, gains)
    z1v = z1(nav.u_r, a1)
    z2v = z2(nav.r, a2.alpha2)
    return ControlOutput(
        tau_u=tau_u(state.theta_hat, nav, kin, a1, a1_dot, gains),
        tau_r=tau_r(state.theta_hat, nav, kin, a2, gains),
        e=kin.e,
        beta=kin.beta,
        z1=z1v,
        z2=z2v,
        alpha1=a1,
        alpha2=a2.alpha2,
        alpha1_dot=a1_dot,
        alpha2a_dot=a2.alpha2a_dot,
        x_d=kin.x_d,
        y_d=kin.y_d,
        gamma=kin.gamma,
        Q=regressor(nav, kin, a1_dot, a2, z1v, z2v),
    )


def theta_hat_dot(Q: tuple[float, ...], gains: Gains) -> tuple[float, ...]:
    """Adaptation law (28): Theta^_dot = Gamma Q with diagonal Gamma."""
    return tuple([g * q for g, q in zip(gains.Gamma, Q, strict=True)])


def update(
    state: ControllerState, Q: tuple[float, ...], dt: float, gains: Gains
) -> ControllerState:
    """Integrate (28) over dt [s] (explicit Euler), then project onto the Theta box if given.

    With diagonal Gamma, clipping each entry to [theta_min, theta_max] is the Gamma-weighted
    projection, which keeps the Lyapunov argument of (25)-(29) (it can only decrease V_adp's
    Theta~ term when the true Theta lies in the box).
    """
    rate = theta_hat_dot(Q, gains)
    lo, hi = gains.theta_min, gains.theta_max
    if lo is not None and hi is not None:
        return ControllerState(
            tuple(
                [
                    min(max(t + dt * d, t_lo), t_hi)
                    for t, d, t_lo, t_hi in zip(state.theta_hat, rate, lo, hi, strict=True)
                ]
            )
        )
    th = [t + dt * d for t, d in zip(state.theta_hat, rate, strict=True)]
    if gains.theta_min is not None:
        th = [max(t, lo) for t, lo in zip(th, gains.theta_min, strict=True)]
    if gains.theta_max is not None:
        th = [min(t, hi) for t, hi in zip(th, gains.theta_max, strict=True)]
    return ControllerState(tuple(th))


def w_beta(kin: Kinematics, psi: float, vcx: float, vcy: float) -> float:
    """(22): the beta-loop perturbation from the current estimation error (target fixed).

    w_beta = -[(V^_c/e) sin(psi - phi^_c) - (V_c/e) sin(psi - phi_c)] cos b
             - [(V^_c/e) cos(psi - phi^_c) - (V_c/e) cos(psi - phi_c)] sin b,
    with (V_c, phi_c) the true current (vcx, vcy). (22) omits the term of a moving target point
    -phi^_c_dot (gamma/e) cos(b + psi - phi^_c), which vanishes once the observer has converged.
    """
    cp, sp = math.cos(psi), math.sin(psi)
    c_par_true = vcx * cp + vcy * sp
    c_perp_true = vcx * sp - vcy * cp
    cb, sb = math.cos(kin.beta), math.sin(kin.beta)
    ie = kin.inv_e
    return -(kin.c_perp - c_perp_true) * ie * cb - (kin.c_par - c_par_true) * ie * sb


def check_conditions(
    params: SireneParams,
    gains: Gains,
    V_c: float,
    epsilon_min: float | None = None,
) -> list[str]:
    """Warnings where the gains break (7), (17a) or, for way-points, (33); empty if none.

    d_vr is taken at v_r = 0 (its minimum, -Y_v), the conservative reading. gamma is f(V_c) of
    Remark 4 (the constant when V_gamma = 0). ``epsilon_min`` is the smallest ball radius of
    the way-points; without it (33) is not checked.
    """
    out: list[str] = []
    d_vr = params.d_vr(0.0)
    m_u = params.m_u
    gam, _ = gamma_f(V_c, gains)
    if not d_vr / m_u > gains.k1:
        out.append(f"(7) d_vr/m_u > k1 fails: {d_vr / m_u:.4g} <= k1 = {gains.k1:.4g}")
    if gam > 0.0 and not gains.k1 > 2.0 * V_c / gam:
        out.append(
            f"(7) k1 > 2 Vc/gamma fails: k1 = {gains.k1:.4g} <= {2.0 * V_c / gam:.4g}"
            f" (Vc = {V_c:.4g} m/s, gamma = {gam:.4g} m)"
        )
    if V_c > 0.0 and not gam > gains.delta:
        out.append(f"(7) gamma > delta fails: gamma = {gam:.4g} m <= delta = {gains.delta:.4g} m")
    if gam > 0.0 and not d_vr > 2.0 * V_c / gam * m_u:
        out.append(
            f"(17a) d_vr > 2 (Vc/gamma) m_u fails: {d_vr:.4g} <= {2.0 * V_c / gam * m_u:.4g}"
        )
    for name in ("k1", "k2", "k3", "k4", "gamma", "delta"):
        if not getattr(gains, name) > 0.0:
            out.append(f"gain {name} must be positive, got {getattr(gains, name)}")
    if any(g < 0.0 for g in gains.Gamma) or len(gains.Gamma) != 11:
        out.append("Gamma must hold 11 non-negative adaptation gains")
    if epsilon_min is not None:
        need = (gains.U_d + V_c) / epsilon_min
        if not gains.k2 > need:
            out.append(f"(33) k2 >= (U_d + Vc)/eps + k2_ fails: k2 = {gains.k2:.4g} <= {need:.4g}")
        if not gains.U_d > V_c:
            out.append(f"(33) U_d > Vc fails: U_d = {gains.U_d:.4g} <= Vc = {V_c:.4g}")
        if not d_vr / m_u > gains.U_d / epsilon_min:
            out.append(
                f"(33) d_vr/m_u > U_d/eps fails: {d_vr / m_u:.4g} <= {gains.U_d / epsilon_min:.4g}"
            )
    return out
