"""Current observer (18)-(19), current speed and continuous direction (Lemma 3.2).

Between position fixes the observer integrates the kinematics (18a)/(19a) with the body
velocities relative to the water and the heading, which arrive faster than the fixes. The
innovation x~ = x - x^ is formed when a fix arrives and held (zero-order hold) until the next
one: this is (18)-(19) with a sampled position measurement. With a fix at every update and a
small dt it reduces to the continuous observer, whose error obeys

    d/dt [x~, v~_cx] = [[-k_x1, 1], [-k_x2, 0]] [x~, v~_cx],   p(s) = s^2 + k_x1 s + k_x2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObserverGains:
    """Observer gains of (18)-(19); the error is stable iff all four are positive."""

    kx1: float = 1.0  # 1/s
    kx2: float = 1.0  # 1/s^2
    ky1: float = 1.0  # 1/s
    ky2: float = 1.0  # 1/s^2


@dataclass(frozen=True)
class ObserverOutput:
    """Estimates and their analytic time derivatives after one update."""

    x_hat: float  # m
    y_hat: float  # m
    vcx_hat: float  # m/s
    vcy_hat: float  # m/s
    vcx_hat_dot: float  # m/s^2, (18b): k_x2 x~
    vcy_hat_dot: float  # m/s^2, (19b): k_y2 y~
    V_c_hat: float  # m/s
    phi_c_hat: float  # rad, continuous (unwrapped)
    V_c_hat_dot: float  # m/s^2
    phi_c_hat_dot: float  # rad/s
    x_tilde: float  # m, innovation held since the last fix
    y_tilde: float  # m


def V_c(vcx: float, vcy: float) -> float:
    """Current speed V_c = |(v_cx, v_cy)| [m/s] (Lemma 3.2)."""
    return math.hypot(vcx, vcy)


def phi_c(vcx: float, vcy: float, phi_prev: float) -> float:
    """Current direction arg(v_cx, v_cy) [rad] taken on the branch nearest ``phi_prev``.

    Lemma 3.2 asks for a continuous phi_c; with V_c = 0 the direction is undefined and the
    previous value is kept.
    """
    if vcx == 0.0 and vcy == 0.0:
        return phi_prev
    raw = math.atan2(vcy, vcx)
    return phi_prev + math.remainder(raw - phi_prev, math.tau)


def V_c_dot(vcx: float, vcy: float, vcx_dot: float, vcy_dot: float) -> float:
    """d/dt V_c = (v_cx v_cx' + v_cy v_cy') / V_c, from (18b)/(19b); 0 at V_c = 0 [m/s^2]."""
    V = math.hypot(vcx, vcy)
    if V == 0.0:
        return 0.0
    return (vcx * vcx_dot + vcy * vcy_dot) / V


def phi_c_dot(vcx: float, vcy: float, vcx_dot: float, vcy_dot: float) -> float:
    """d/dt phi_c = (v_cx v_cy' - v_cy v_cx') / V_c^2, from (18b)/(19b); 0 at V_c = 0 [rad/s]."""
    V2 = vcx * vcx + vcy * vcy
    if V2 == 0.0:
        return 0.0
    return (vcx * vcy_dot - vcy * vcx_dot) / V2


def characteristic_polynomial(k1: float, k2: float) -> tuple[float, float, float]:
    """Coefficients (1, k1, k2) of p(s) = s^2 + k1 s + k2 of the error system of (18)."""
    return (1.0, float(k1), float(k2))


def error_matrix(k1: float, k2: float) -> np.ndarray:
    """The matrix A of d/dt [x~, v~_c] = A [x~, v~_c] for (18) (or (19) with k_y1, k_y2)."""
    return np.array([[-k1, 1.0], [-k2, 0.0]])


def is_hurwitz(k1: float, k2: float) -> bool:
    """True iff every root of s^2 + k1 s + k2 has a strictly negative real part (k1, k2 > 0)."""
    return bool(np.all(np.roots(characteristic_polynomial(k1, k2)).real < 0.0))


def sampled_is_stable(k1: float, k2: float, dt: float, fix_period: float) -> bool:
    """Stability of the error of this implementation: Euler steps of dt, innovation held.

    Over one fix period of n = fix_period / dt updates the error maps by M = sum of powers of
    the Euler matrix applied to a held innovation; stable iff its spectral radius is below 1.
    """
    n = max(1, round(fix_period / dt))
    # state (x~, v~) just after a fix; during the period x^ and v^ move with the held x~_0
    # x~_{j+1} = x~_j + dt (v~_j - k1 x~_0), v~_{j+1} = v~_j - dt k2 x~_0
    A = np.eye(2)
    for _ in range(n):
        A = np.array([[1.0, dt], [0.0, 1.0]]) @ A + np.array([[-dt * k1, 0.0], [-dt * k2, 0.0]])
    return bool(np.max(np.abs(np.linalg.eigvals(A))) < 1.0)


@dataclass
class CurrentObserver:
    """The observer (18)-(19) with explicit state (x^, y^, v^_cx, v^_cy) and held innovation.

    Call ``update`` at the navigation rate with the latest u_r, v_r, psi; pass the position
    fix (x_meas, y_meas) only on the update at which a new fix has arrived, ``None``
    otherwise. ``phi_c_hat`` is kept continuous (Lemma 3.2).
    """

    gains: ObserverGains
    x_hat: float = 0.0
    y_hat: float = 0.0
    vcx_hat: float = 0.0
    vcy_hat: float = 0.0
    x_tilde: float = 0.0
    y_tilde: float = 0.0
    phi_c_hat: float = 0.0
    initialised: bool = False

    def update(
        self,
        x_meas: float | None,
        y_meas: float | None,
        u_r: float,
        v_r: float,
        psi: float,
        dt: float,
    ) -> ObserverOutput:
        """Take a new fix if given, then integrate (18)-(19) over dt [s] (explicit Euler).

        On the very first fix x^, y^ are set to it (the current estimate stays 0), so the
        observer does not start with a spurious position error.
        """
        self.advance(x_meas, y_meas, u_r, v_r, psi, dt)
        return self.output()

    def advance(
        self,
        x_meas: float | None,
        y_meas: float | None,
        u_r: float,
        v_r: float,
        psi: float,
        dt: float,
    ) -> tuple[float, float, float, float]:
        """``update`` without building its output: the new (v^_cx, v^_cy) and their
        derivatives (18b)/(19b) k_x2 x~, k_y2 y~, all a node needs at every step."""
        g = self.gains
        if x_meas is not None and y_meas is not None:
            if not self.initialised:
                self.x_hat, self.y_hat = x_meas, y_meas
                self.initialised = True
            self.x_tilde = x_meas - self.x_hat
            self.y_tilde = y_meas - self.y_hat
        vcx_dot = g.kx2 * self.x_tilde
        vcy_dot = g.ky2 * self.y_tilde
        c = math.cos(psi)
        s = math.sin(psi)
        self.x_hat += dt * (u_r * c - v_r * s + self.vcx_hat + g.kx1 * self.x_tilde)
        self.y_hat += dt * (u_r * s + v_r * c + self.vcy_hat + g.ky1 * self.y_tilde)
        self.vcx_hat += dt * vcx_dot
        self.vcy_hat += dt * vcy_dot
        self.phi_c_hat = phi_c(self.vcx_hat, self.vcy_hat, self.phi_c_hat)
        return self.vcx_hat, self.vcy_hat, vcx_dot, vcy_dot

    def output(self) -> ObserverOutput:
        """The current estimates with V^_c, phi^_c and their derivatives from (18b)/(19b)."""
        g = self.gains
        vx, vy = self.vcx_hat, self.vcy_hat
        vx_dot = g.kx2 * self.x_tilde
        vy_dot = g.ky2 * self.y_tilde
        return ObserverOutput(
            x_hat=self.x_hat,
            y_hat=self.y_hat,
            vcx_hat=vx,
            vcy_hat=vy,
            vcx_hat_dot=vx_dot,
            vcy_hat_dot=vy_dot,
            V_c_hat=V_c(vx, vy),
            phi_c_hat=self.phi_c_hat,
            V_c_hat_dot=V_c_dot(vx, vy, vx_dot, vy_dot),
            phi_c_hat_dot=phi_c_dot(vx, vy, vx_dot, vy_dot),
            x_tilde=self.x_tilde,
            y_tilde=self.y_tilde,
        )


@dataclass
class CurrentSmoother:
    """Critically damped second-order low-pass on the current estimate, for the controller.

    Not in the paper. The controller's alpha1_dot, alpha2_dot need d/dt of the current estimate
    it uses; for the raw observer that is (18b) k_x2 x~, the innovation itself, i.e. raw
    position noise, and it is multiplied by gamma / V^_c (tens of metres per m/s) through the
    moving target point (21). This stage passes the estimate through
    v_bar'' = omega^2 (v^ - v_bar) - 2 omega v_bar' and hands the controller v_bar and its state
    v_bar' (analytic, not a difference). The current is constant, so a slow filter costs only
    convergence time. ``omega`` [rad/s] <= 0 makes it a pass-through of the observer output.
    """

    omega: float = 0.05
    vcx_bar: float = 0.0
    vcy_bar: float = 0.0
    vcx_bar_dot: float = 0.0
    vcy_bar_dot: float = 0.0

    def update(self, out: ObserverOutput, dt: float) -> tuple[float, float, float, float]:
        """Advance by dt [s] (semi-implicit Euler); return (v_cx, v_cy, v_cx', v_cy')."""
        return self.advance(out.vcx_hat, out.vcy_hat, out.vcx_hat_dot, out.vcy_hat_dot, dt)

    def advance(
        self, vcx_hat: float, vcy_hat: float, vcx_hat_dot: float, vcy_hat_dot: float, dt: float
    ) -> tuple[float, float, float, float]:
        """``update`` from the observer's (v^_cx, v^_cy) and derivatives (``advance``'s)."""
        w = self.omega
        if w <= 0.0:
            return vcx_hat, vcy_hat, vcx_hat_dot, vcy_hat_dot
        self.vcx_bar_dot += dt * (w * w * (vcx_hat - self.vcx_bar) - 2.0 * w * self.vcx_bar_dot)
        self.vcy_bar_dot += dt * (w * w * (vcy_hat - self.vcy_bar) - 2.0 * w * self.vcy_bar_dot)
        self.vcx_bar += dt * self.vcx_bar_dot
        self.vcy_bar += dt * self.vcy_bar_dot
        return self.vcx_bar, self.vcy_bar, self.vcx_bar_dot, self.vcy_bar_dot
