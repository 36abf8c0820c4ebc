"""Sirene-class 3-DOF horizontal-plane AUV model: kinematics (1) and dynamics (2) with a current.

Frames and symbols follow Aguiar & Pascoal (the paper). {U} is the inertial frame (x, y in m,
heading psi in rad); {B} is the body frame, x_B forward. u_r, v_r [m/s] are the body-axis
components of the velocity relative to the water, r [rad/s] the yaw rate. The current
(v_cx, v_cy) [m/s] is constant and expressed in {U}.

The state is the 6-tuple (x, y, psi, u_r, v_r, r). The hot path (``derivatives``, ``rk4_step``)
uses plain floats and ``math`` only: it runs well over 100k steps per second of wall time.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

State = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class SireneParams:
    """Hydrodynamic and thruster parameters of a Sirene-class vehicle (SI units).

    The paper gives none (it cites a thesis); this set is derived from the vehicle's size
    (4.0 m x 1.6 m x 1.96 m, 4000 kg dry) as documented in DESIGN.md "Vehicle parameters".
    Added-mass derivatives (X_udot, Y_vdot, N_rdot) are negative by convention, as are the
    linear (X_u, Y_v, N_r) and quadratic (X_uu = X_|u|u, Y_vv = Y_|v|v, N_rr = N_|r|r) damping
    derivatives.
    """

    m: float = 4000.0  # kg, mass
    I_z: float = 6200.0  # kg m^2, yaw inertia
    X_udot: float = -1500.0  # kg
    Y_vdot: float = -3500.0  # kg
    N_rdot: float = -2500.0  # kg m^2
    X_u: float = -100.0  # kg/s
    X_uu: float = -1450.0  # kg/m
    Y_v: float = -1500.0  # kg/s
    Y_vv: float = -4500.0  # kg/m
    N_r: float = -1500.0  # kg m^2/s
    N_rr: float = -8000.0  # kg m^2
    thrust_max: float = 1500.0  # N, per back thruster, symmetric limit
    thruster_arm: float = 0.6  # m, lateral distance of each back thruster from the centre line

    @property
    def m_u(self) -> float:
        """m_u := m - X_udot [kg], surge mass with added mass (below (2))."""
        return self.m - self.X_udot

    @property
    def m_v(self) -> float:
        """m_v := m - Y_vdot [kg], sway mass with added mass (below (2))."""
        return self.m - self.Y_vdot

    @property
    def m_r(self) -> float:
        """m_r := I_z - N_rdot [kg m^2], yaw inertia with added inertia (below (2))."""
        return self.I_z - self.N_rdot

    @property
    def m_uv(self) -> float:
        """m_uv := m_u - m_v [kg] (below (2)); drives the Munk moment in (2c)."""
        return self.m_u - self.m_v

    def d_ur(self, u_r: float) -> float:
        """d_ur := -X_u - X_|u|u |u_r| [kg/s], surge damping (below (2))."""
        return -self.X_u - self.X_uu * abs(u_r)

    def d_vr(self, v_r: float) -> float:
        """d_vr := -Y_v - Y_|v|v |v_r| [kg/s], sway damping (below (2))."""
        return -self.Y_v - self.Y_vv * abs(v_r)

    def d_r(self, r: float) -> float:
        """d_r := -N_r - N_|r|r |r| [kg m^2/s], yaw damping (below (2))."""
        return -self.N_r - self.N_rr * abs(r)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SireneParams:
        """Build from a mapping of field names to numbers; unknown keys raise ValueError."""
        names = {f.name for f in fields(cls)}
        for key in data:
            if key not in names:
                raise ValueError(f"unknown vehicle parameter {key!r}")
        return cls(**{k: float(v) for k, v in data.items()})

    def to_dict(self) -> dict[str, float]:
        """Plain mapping of every field, the inverse of ``from_dict``."""
        return asdict(self)


def derivatives(
    state: State, tau_u: float, tau_r: float, vcx: float, vcy: float, params: SireneParams
) -> State:
    """Time derivative of the state under kinematics (1) and dynamics (2).

    (1): x' = u_r cos psi - v_r sin psi + v_cx, y' = u_r sin psi + v_r cos psi + v_cy, psi' = r.
    (2a): m_u u_r' - m_v v_r r + d_ur u_r = tau_u.   (2b): m_v v_r' + m_u u_r r + d_vr v_r = 0.
    (2c): m_r r' - m_uv u_r v_r + d_r r = tau_r.
    tau_u [N] is the surge force and tau_r [N m] the yaw torque; (v_cx, v_cy) the current.
    """
    p = params
    _, _, psi, u, v, r = state
    c = math.cos(psi)
    s = math.sin(psi)
    m_u = p.m - p.X_udot
    m_v = p.m - p.Y_vdot
    m_r = p.I_z - p.N_rdot
    return (
        u * c - v * s + vcx,
        u * s + v * c + vcy,
        r,
        (tau_u + m_v * v * r - (-p.X_u - p.X_uu * abs(u)) * u) / m_u,
        (-m_u * u * r - (-p.Y_v - p.Y_vv * abs(v)) * v) / m_v,
        (tau_r + (m_u - m_v) * u * v - (-p.N_r - p.N_rr * abs(r)) * r) / m_r,
    )


def rk4_step(
    state: State,
    tau_u: float,
    tau_r: float,
    vcx: float,
    vcy: float,
    params: SireneParams,
    dt: float,
) -> State:
    """One classical Runge-Kutta step of (1)-(2) over dt [s] with tau_u, tau_r held constant.

    The derivative is inlined (no per-stage function call) because this is the simulator's hot
    path; it is the same expression as ``derivatives``, which the tests hold it against.
    """
    p = params
    m_u = p.m - p.X_udot
    m_v = p.m - p.Y_vdot
    m_r = p.I_z - p.N_rdot
    m_uv = m_u - m_v
    Xu, Xuu, Yv, Yvv, Nr, Nrr = -p.X_u, -p.X_uu, -p.Y_v, -p.Y_vv, -p.N_r, -p.N_rr
    cos, sin = math.cos, math.sin
    x, y, psi, u, v, r = state
    h = 0.5 * dt

    c = cos(psi)
    s = sin(psi)
    k1x = u * c - v * s + vcx
    k1y = u * s + v * c + vcy
    k1p = r
    k1u = (tau_u + m_v * v * r - (Xu + Xuu * abs(u)) * u) / m_u
    k1v = (-m_u * u * r - (Yv + Yvv * abs(v)) * v) / m_v
    k1r = (tau_r + m_uv * u * v - (Nr + Nrr * abs(r)) * r) / m_r

    p2 = psi + h * k1p
    u2 = u + h * k1u
    v2 = v + h * k1v
    r2 = r + h * k1r
    c = cos(p2)
    s = sin(p2)
    k2x = u2 * c - v2 * s + vcx
    k2y = u2 * s + v2 * c + vcy
    k2p = r2
    k2u = (tau_u + m_v * v2 * r2 - (Xu + Xuu * abs(u2)) * u2) / m_u
    k2v = (-m_u * u2 * r2 - (Yv + Yvv * abs(v2)) * v2) / m_v
    k2r = (tau_r + m_uv * u2 * v2 - (Nr + Nrr * abs(r2)) * r2) / m_r

    p3 = psi + h * k2p
    u3 = u + h * k2u
    v3 = v + h * k2v
    r3 = r + h * k2r
    c = cos(p3)
    s = sin(p3)
    k3x = u3 * c - v3 * s + vcx
    k3y = u3 * s + v3 * c + vcy
    k3p = r3
    k3u = (tau_u + m_v * v3 * r3 - (Xu + Xuu * abs(u3)) * u3) / m_u
    k3v = (-m_u * u3 * r3 - (Yv + Yvv * abs(v3)) * v3) / m_v
    k3r = (tau_r + m_uv * u3 * v3 - (Nr + Nrr * abs(r3)) * r3) / m_r

    p4 = psi + dt * k3p
    u4 = u + dt * k3u
    v4 = v + dt * k3v
    r4 = r + dt * k3r
    c = cos(p4)
    s = sin(p4)
    k4x = u4 * c - v4 * s + vcx
    k4y = u4 * s + v4 * c + vcy
    k4p = r4
    k4u = (tau_u + m_v * v4 * r4 - (Xu + Xuu * abs(u4)) * u4) / m_u
    k4v = (-m_u * u4 * r4 - (Yv + Yvv * abs(v4)) * v4) / m_v
    k4r = (tau_r + m_uv * u4 * v4 - (Nr + Nrr * abs(r4)) * r4) / m_r

    w = dt / 6.0
    return (
        x + w * (k1x + 2.0 * k2x + 2.0 * k3x + k4x),
        y + w * (k1y + 2.0 * k2y + 2.0 * k3y + k4y),
        psi + w * (k1p + 2.0 * k2p + 2.0 * k3p + k4p),
        u + w * (k1u + 2.0 * k2u + 2.0 * k3u + k4u),
        v + w * (k1v + 2.0 * k2v + 2.0 * k3v + k4v),
        r + w * (k1r + 2.0 * k2r + 2.0 * k3r + k4r),
    )


def steady_surge(tau_u: float, params: SireneParams) -> float:
    """Steady surge speed u_r solving d_ur(u_r) u_r = tau_u from (2a) with v_r = r = 0.

    With d_ur = -X_u - X_|u|u |u_r| this is the quadratic a|u|u + b u = tau_u, a = -X_|u|u,
    b = -X_u, solved in closed form with the sign of tau_u.
    """
    a = -params.X_uu
    b = -params.X_u
    mag = abs(tau_u)
    u = mag / b if a == 0.0 else (-b + math.sqrt(b * b + 4.0 * a * mag)) / (2.0 * a)
    return math.copysign(u, tau_u)
