"""Two back thrusters: allocation, per-thruster saturation, first-order lag, back to (tau_u, tau_r).

Sign convention: {B} has x_B forward and y_B to port (z_B up), so a positive yaw torque tau_r
turns the nose to port (psi increases, as in (1)). The left (port) thruster sits at
y_B = +arm and the right (starboard) one at y_B = -arm, both pushing along x_B. Then

    tau_u = F_l + F_r,    tau_r = arm (F_r - F_l).

With a z-down body frame (y_B to starboard) the yaw sign flips; pass ``yaw_sign=-1`` if the
hardware is wired that way. The paper ignores actuator dynamics; the lag and saturation here
are the emulated hardware, not part of the control law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ThrusterParams:
    """Limits and lag of the thruster pair (SI units)."""

    thrust_max: float = 1500.0  # N, |F| <= thrust_max for each thruster
    arm: float = 0.6  # m, lateral distance of each thruster from the centre line
    time_constant: float = 0.2  # s, first-order lag of the thrust response; 0 means none
    yaw_sign: float = 1.0  # +1: tau_r = arm (F_r - F_l); -1: tau_r = arm (F_l - F_r)


@dataclass(frozen=True)
class ThrusterState:
    """Thrust [N] each thruster is delivering now; the only state of the emulated pair."""

    F_l: float = 0.0
    F_r: float = 0.0


@dataclass(frozen=True)
class ThrusterOutput:
    """What the pair actually applies, and whether each command was clipped."""

    F_l: float
    F_r: float
    tau_u: float
    tau_r: float
    saturated_l: bool
    saturated_r: bool


def allocate(tau_u: float, tau_r: float, params: ThrusterParams) -> tuple[float, float]:
    """Invert tau_u = F_l + F_r, tau_r = s arm (F_r - F_l) for the setpoints (F_l, F_r) [N]."""
    half_u = 0.5 * tau_u
    half_r = 0.5 * params.yaw_sign * tau_r / params.arm
    return half_u - half_r, half_u + half_r


def forces_to_tau(F_l: float, F_r: float, params: ThrusterParams) -> tuple[float, float]:
    """Map thrusts (F_l, F_r) [N] to (tau_u [N], tau_r [N m]): the forward map of ``allocate``."""
    return F_l + F_r, params.yaw_sign * params.arm * (F_r - F_l)


def deliverable(
    tau_u: float, tau_r: float, params: ThrusterParams
) -> tuple[float, float, float, float]:
    """Remark 1 for a commanded (tau_u, tau_r): allocate, clip each thrust to its limit, and
    the (tau_u, tau_r) of the clipped pair: (F_l, F_r [N], tau_u [N], tau_r [N m]). Every
    source of ``thrusters/cmd`` (the controller, the ROS 2 bridge) commands through this, so
    no command asks for more than the pair can deliver."""
    F_l, F_r = allocate(tau_u, tau_r, params)
    F_l = saturate(F_l, params)[0]
    F_r = saturate(F_r, params)[0]
    return F_l, F_r, *forces_to_tau(F_l, F_r, params)


def saturate(thrust: float, params: ThrusterParams) -> tuple[float, bool]:
    """Clip one thrust setpoint [N] to +-thrust_max; return it and whether it was clipped."""
    limit = params.thrust_max
    if thrust > limit:
        return limit, True
    if thrust < -limit:
        return -limit, True
    return thrust, False


def step(
    state: ThrusterState,
    F_l_cmd: float,
    F_r_cmd: float,
    dt: float,
    params: ThrusterParams,
) -> tuple[ThrusterState, ThrusterOutput]:
    """Advance the pair by dt [s] towards the saturated setpoints with a first-order lag.

    The lag F' = (F_cmd - F) / T is integrated exactly for a command held over dt, so the
    response does not depend on the rate at which this runs. Returns the new state and the
    applied thrusts, the resulting (tau_u, tau_r) and the saturation flags.
    """
    F_l_sat, sat_l = saturate(F_l_cmd, params)
    F_r_sat, sat_r = saturate(F_r_cmd, params)
    new = respond(state, F_l_sat, F_r_sat, dt, params)
    tau_u, tau_r = forces_to_tau(new.F_l, new.F_r, params)
    return new, ThrusterOutput(new.F_l, new.F_r, tau_u, tau_r, sat_l, sat_r)


def respond(
    state: ThrusterState, F_l_sat: float, F_r_sat: float, dt: float, params: ThrusterParams
) -> ThrusterState:
    """The first-order lag of ``step`` alone: the pair after dt [s] of saturated setpoints."""
    T = params.time_constant
    a = 1.0 if T <= 0.0 else 1.0 - math.exp(-dt / T)
    return ThrusterState(
        state.F_l + a * (F_l_sat - state.F_l), state.F_r + a * (F_r_sat - state.F_r)
    )
