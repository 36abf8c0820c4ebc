"""Closed-loop proof in one plain Python loop: no runtime, no Zenoh, fixed rates on a 200 Hz tick.

Rates (Hz): model RK4 200, thrusters 50, sensors position 10 / heading 25 / velocity 10 /
gyro 50, navigation (observer) 50, controller 25, switching 5. Every published value is held
(zero-order hold) and a consumer stepping at tick k sees only what was published at ticks
before k: all due nodes read one snapshot of the bus, then their outputs are committed
together. Sensors sample the true state at their own tick. Noise is the paper's zero-mean
uniform noise of 5 % of each measurement, on x, y, psi, u_r, v_r and r, from per-sensor seeded
generators.

``python bench/plain_loop.py`` runs the five scenarios of the paper with and without noise and
prints a table with the wall time and real-time factor, then the rate of ``rk4_step`` alone
(the model's share of every simulated step; it was above 100,000 steps/s when the runtime was
built).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nodes.math import control as ctl
from nodes.math import thrusters as thr
from nodes.math.model import SireneParams, rk4_step
from nodes.math.noise import make_noise
from nodes.math.observer import CurrentObserver, CurrentSmoother, ObserverGains
from nodes.math.switching import Switching

TICK_HZ = 200
RATES_HZ = {
    "thrusters": 50,
    "position": 10,
    "heading": 25,
    "velocity": 10,
    "gyro": 50,
    "navigation": 50,
    "controller": 25,
    "switching": 5,
}
PAPER_WAYPOINTS = (
    (25.0, 0.0),
    (50.0, 0.0),
    (75.0, 0.0),
    (100.0, 0.0),
    (125.0, 0.0),
    (125.0, -25.0),
    (125.0, -50.0),
    (125.0, -75.0),
    (125.0, -100.0),
    (125.0, -125.0),
    (125.0, -125.0),
)
PAPER_EPSILON = (5.0, 5.0, 5.0, 5.0, 20.0, 5.0, 5.0, 5.0, 5.0, 5.0)

SMOOTHER_OMEGA = 0.05  # rad/s, CurrentSmoother between observer and controller (not in the paper)
POSITIONING_GAINS = {"k1": 0.04, "k2": 0.8, "k3": 2.0e3, "k4": 500.0, "gamma": 15.0}
WAYPOINT_GAINS = {"k1": 0.04, "k2": 1.8, "k3": 1.0e3, "k4": 500.0, "gamma": 15.0}

SCENARIOS: list[dict[str, Any]] = [
    {
        "name": "positioning Vc=0",
        "initial": (-25.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        "waypoints": ((0.0, 0.0),),
        "epsilon": (),
        "V_c": 0.0,
        "phi_c": 0.0,
        "gains": POSITIONING_GAINS,
        "observer": {"kx1": 1.0, "kx2": 1.0, "ky1": 1.0, "ky2": 1.0},
        "smoother_omega": SMOOTHER_OMEGA,
        "duration": 400.0,
    },
    {
        "name": "positioning Vc=0.5",
        "initial": (-25.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        "waypoints": ((0.0, 0.0),),
        "epsilon": (),
        "V_c": 0.5,
        "phi_c": math.pi / 4,
        "gains": POSITIONING_GAINS,
        "observer": {"kx1": 1.0, "kx2": 1.0, "ky1": 1.0, "ky2": 1.0},
        "smoother_omega": SMOOTHER_OMEGA,
        "duration": 400.0,
    },
    {
        "name": "waypoints Ud=0.5 Vc=0",
        "initial": (0.0,) * 6,
        "waypoints": PAPER_WAYPOINTS,
        "epsilon": PAPER_EPSILON,
        "V_c": 0.0,
        "phi_c": 0.0,
        "gains": {**WAYPOINT_GAINS, "U_d": 0.5},
        "observer": {"kx1": 1.0, "kx2": 0.25, "ky1": 1.0, "ky2": 0.25},
        "smoother_omega": SMOOTHER_OMEGA,
        "duration": 900.0,
    },
    {
        "name": "waypoints Ud=0.5 Vc=0.2",
        "initial": (0.0,) * 6,
        "waypoints": PAPER_WAYPOINTS,
        "epsilon": PAPER_EPSILON,
        "V_c": 0.2,
        "phi_c": math.pi / 4,
        "gains": {**WAYPOINT_GAINS, "U_d": 0.5},
        "observer": {"kx1": 1.0, "kx2": 0.25, "ky1": 1.0, "ky2": 0.25},
        "smoother_omega": SMOOTHER_OMEGA,
        "duration": 900.0,
    },
    {
        "name": "waypoints Ud=1.0 Vc=0.2",
        "initial": (0.0,) * 6,
        "waypoints": PAPER_WAYPOINTS,
        "epsilon": PAPER_EPSILON,
        "V_c": 0.2,
        "phi_c": math.pi / 4,
        "gains": {**WAYPOINT_GAINS, "U_d": 1.0},
        "observer": {"kx1": 1.0, "kx2": 0.25, "ky1": 1.0, "ky2": 0.25},
        "smoother_omega": SMOOTHER_OMEGA,
        "duration": 600.0,
    },
]


def _wrap(angle: float) -> float:
    """Angle in (-pi, pi]."""
    return math.remainder(angle, math.tau)


def run(scenario: dict[str, Any], seed: int, noise: bool) -> dict[str, Any]:
    """Run one scenario to its duration and return its figures (see ``FIGURES``)."""
    params = SireneParams(**scenario.get("params", {}))
    Vc, phic = float(scenario["V_c"]), float(scenario["phi_c"])
    vcx, vcy = Vc * math.cos(phic), Vc * math.sin(phic)
    theta_true = ctl.theta(params)
    mismatch = float(scenario.get("mismatch", 0.5))
    theta0 = tuple((1.0 + mismatch) * t for t in theta_true)
    lo, hi = ctl.theta_bounds(theta0, 4.0)
    gains = ctl.Gains(**scenario["gains"], theta_min=lo, theta_max=hi)
    tparams = thr.ThrusterParams(thrust_max=params.thrust_max, arm=params.thruster_arm)
    switching = Switching.create(scenario["waypoints"], scenario["epsilon"])
    observer = CurrentObserver(ObserverGains(**scenario["observer"]))
    smoother = CurrentSmoother(float(scenario["smoother_omega"]))
    cstate = ctl.ControllerState(theta0)
    tstate = thr.ThrusterState()

    seqs = np.random.SeedSequence(seed).spawn(4)
    cfg = {"uniform": 0.05} if noise else {}
    sensors = {
        name: make_noise(cfg, np.random.default_rng(s))
        for name, s in zip(("position", "heading", "velocity", "gyro"), seqs, strict=True)
    }

    dt = 1.0 / TICK_HZ
    every = {name: TICK_HZ // hz for name, hz in RATES_HZ.items()}
    n_ticks = round(float(scenario["duration"]) * TICK_HZ)
    state = tuple(float(v) for v in scenario["initial"])

    bus: dict[str, Any] = {"applied": (0.0, 0.0), "cmd": None, "target": None, "nav": None}
    for name in ("position", "heading", "velocity", "gyro"):
        bus[name] = None
    pos_seq_seen = -1
    pos_seq = 0
    waypoints = switching.waypoints
    radii = switching.radii
    n_pts = len(waypoints)
    visit_times: list[float | None] = [None] * (n_pts - 1)
    next_ball = 0
    switch_times: list[float] = []
    log_t, log_d, log_vc, log_vc_bar = [], [], [], []
    sat_count = 0
    thr_count = 0
    max_tau = [0.0, 0.0]
    p_final = waypoints[-1]

    for k in range(n_ticks):
        t = k * dt
        new: dict[str, Any] = {}
        x, y, psi, u, v, r = state
        if k % every["position"] == 0:
            s = sensors["position"]((x, y))
            if s is not None:
                pos_seq += 1
                new["position"] = (pos_seq, s)
        if k % every["heading"] == 0:
            s = sensors["heading"]((_wrap(psi),))
            if s is not None:
                new["heading"] = s[0]
        if k % every["velocity"] == 0:
            s = sensors["velocity"]((u, v))
            if s is not None:
                new["velocity"] = s
        if k % every["gyro"] == 0:
            s = sensors["gyro"]((r,))
            if s is not None:
                new["gyro"] = s[0]

        ready = all(bus[n] is not None for n in ("position", "heading", "velocity", "gyro"))
        if k % every["navigation"] == 0 and ready:
            seq, (xm, ym) = bus["position"]
            um, vm = bus["velocity"]
            fix = seq != pos_seq_seen
            pos_seq_seen = seq
            ob = observer.update(
                xm if fix else None,
                ym if fix else None,
                um,
                vm,
                bus["heading"],
                every["navigation"] * dt,
            )
            vcx_s, vcy_s, vcx_s_dot, vcy_s_dot = smoother.update(ob, every["navigation"] * dt)
            new["nav"] = (
                ctl.NavInput(
                    ob.x_hat,
                    ob.y_hat,
                    bus["heading"],
                    um,
                    vm,
                    bus["gyro"],
                    vcx_s,
                    vcy_s,
                    vcx_s_dot,
                    vcy_s_dot,
                    ob.phi_c_hat,
                ),
                ob.V_c_hat,
                math.hypot(vcx_s, vcy_s),
            )
        if k % every["switching"] == 0 and bus["nav"] is not None:
            nav = bus["nav"][0]
            before = switching.sigma
            switching = switching.step((nav.x, nav.y))
            if switching.sigma != before:
                switch_times.append(t)
            px, py = switching.p_sigma
            new["target"] = ctl.Target(px, py, switching.final)
        if k % every["controller"] == 0 and bus["nav"] is not None and bus["target"] is not None:
            out = ctl.control(bus["nav"][0], bus["target"], cstate, gains)
            cstate = ctl.update(cstate, out.Q, every["controller"] * dt, gains)
            new["cmd"] = (out.tau_u, out.tau_r)
        if k % every["thrusters"] == 0:
            tau_cmd = bus["cmd"] if bus["cmd"] is not None else (0.0, 0.0)
            F_l, F_r = thr.allocate(tau_cmd[0], tau_cmd[1], tparams)
            tstate, tout = thr.step(tstate, F_l, F_r, every["thrusters"] * dt, tparams)
            new["applied"] = (tout.tau_u, tout.tau_r)
            thr_count += 1
            sat_count += tout.saturated_l or tout.saturated_r
            max_tau[0] = max(max_tau[0], abs(tout.tau_u))
            max_tau[1] = max(max_tau[1], abs(tout.tau_r))

        if next_ball < n_pts - 1:
            bx, by = waypoints[next_ball]
            if math.hypot(x - bx, y - by) <= radii[next_ball]:
                visit_times[next_ball] = t
                next_ball += 1
        if k % (TICK_HZ // 10) == 0:
            log_t.append(t)
            log_d.append(math.hypot(x - p_final[0], y - p_final[1]))
            log_vc.append(bus["nav"][1] if bus["nav"] is not None else 0.0)
            log_vc_bar.append(bus["nav"][2] if bus["nav"] is not None else 0.0)

        tau_u, tau_r = bus["applied"]
        state = rk4_step(state, tau_u, tau_r, vcx, vcy, params, dt)
        bus.update(new)

    x, y, psi, u, v, r = state
    t_arr = np.array(log_t)
    last = t_arr >= t_arr[-1] - 100.0
    psi_err = math.degrees(_wrap(psi - phic - math.pi)) if Vc > 0 else float("nan")
    theta_err = np.linalg.norm(np.array(cstate.theta_hat) - np.array(theta_true))
    return {
        "final_distance": math.hypot(x - p_final[0], y - p_final[1]),
        "mean_distance_last100": float(np.mean(np.array(log_d)[last])),
        "psi_error_deg": psi_err,
        "u_r_final": u,
        "V_c_hat_final": log_vc[-1],
        "V_c_bar_final": log_vc_bar[-1],
        "V_c_hat_error_pct": 100.0 * abs(log_vc[-1] - Vc) / Vc if Vc > 0 else float("nan"),
        "balls_in_order": next_ball == n_pts - 1,
        "balls_visited": next_ball,
        "balls_total": n_pts - 1,
        "sigma_final": switching.sigma,
        "switch_times": switch_times,
        "visit_times": visit_times,
        "max_tau_u": max_tau[0],
        "max_tau_r": max_tau[1],
        "saturated_fraction": sat_count / max(1, thr_count),
        "theta_error_norm": float(theta_err),
        "duration": float(scenario["duration"]),
        "ticks": n_ticks,
    }


def _check(sc: dict[str, Any], f: dict[str, Any], noise: bool) -> list[str]:
    """The closed-loop criteria (see tests/nodes/test_scenarios.py); returns failures."""
    fails = []
    positioning = len(sc["waypoints"]) == 1
    if not noise:
        if f["final_distance"] >= 0.5:
            fails.append("final distance >= 0.5 m")
        if positioning and sc["V_c"] > 0:
            if abs(f["psi_error_deg"]) >= 5.0:
                fails.append("psi not within 5 deg of phi_c + pi")
            if abs(f["u_r_final"] - sc["V_c"]) >= 0.02:
                fails.append("u_r not within 0.02 of Vc")
            if f["V_c_hat_error_pct"] >= 2.0:
                fails.append("V_c_hat not within 2 %")
        if not positioning and not f["balls_in_order"]:
            fails.append("balls not all visited")
    else:
        if positioning and sc["V_c"] > 0 and f["mean_distance_last100"] >= 1.0:
            fails.append("mean distance over last 100 s >= 1 m")
        if not positioning and not f["balls_in_order"]:
            fails.append("balls not all visited")
        if f["final_distance"] >= 5.0:
            fails.append("final distance >= 5 m (aim)")
    return fails


def main() -> int:
    """Run every scenario with and without noise; print the table, wall time and RT factor."""
    header = (
        f"{'scenario':26s} {'noise':5s} {'T[s]':>5s} {'d_end':>7s} {'d_100':>7s} "
        f"{'dpsi[deg]':>9s} {'u_end':>6s} {'Vc^':>6s} {'Vc_bar':>6s} {'balls':>6s} {'sat%':>5s} "
        f"{'wall[s]':>7s} {'RTF':>6s}  verdict"
    )
    print(header)
    total_wall = 0.0
    total_sim = 0.0
    ok = True
    for noise in (False, True):
        for sc in SCENARIOS:
            t0 = time.perf_counter()
            f = run(sc, seed=1, noise=noise)
            wall = time.perf_counter() - t0
            total_wall += wall
            total_sim += f["duration"]
            fails = _check(sc, f, noise)
            ok = ok and not fails
            print(
                f"{sc['name']:26s} {'yes' if noise else 'no':5s} {f['duration']:5.0f} "
                f"{f['final_distance']:7.3f} {f['mean_distance_last100']:7.3f} "
                f"{f['psi_error_deg']:9.2f} {f['u_r_final']:6.3f} {f['V_c_hat_final']:6.3f} "
                f"{f['V_c_bar_final']:6.3f} "
                f"{f['balls_visited']:>2d}/{f['balls_total']:<3d} "
                f"{100 * f['saturated_fraction']:5.1f} {wall:7.2f} {f['duration'] / wall:6.0f}  "
                f"{'ok' if not fails else '; '.join(fails)}"
            )
    print(
        f"total: {total_sim:.0f} s simulated in {total_wall:.2f} s wall, "
        f"real-time factor {total_sim / total_wall:.0f}"
    )
    print(f"rk4_step alone: {rk4_rate():.0f} steps/s (median of 5 rounds of 20,000)")
    return 0 if ok else 1


def rk4_rate(steps: int = 20_000, rounds: int = 5) -> float:
    """Median steps per wall-clock second of the model's RK4 step (eq. 1), from rest at u=0.5."""
    params = SireneParams()
    rates = []
    for _ in range(rounds):
        state = (0.0, 0.0, 0.0, 0.5, 0.1, 0.01)
        t0 = time.perf_counter()
        for _ in range(steps):
            state = rk4_step(state, 1000.0, 100.0, 0.1, 0.1, params, 0.005)
        rates.append(steps / (time.perf_counter() - t0))
    return sorted(rates)[rounds // 2]


if __name__ == "__main__":
    raise SystemExit(main())
