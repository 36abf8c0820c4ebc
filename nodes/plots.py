"""Paper-style figures of a recorded run (Fig. 4-14 of Aguiar & Pascoal), read from its MCAP.

``hil check RUN.mcap --plots DIR`` writes one PNG per figure: the xy trajectory with the
way-point balls and the current, the velocities u_r, v_r, r, the errors e, beta and
psi - phi_c + pi, the forces tau_u, tau_r, the parameter error ||Theta~|| (Theta of the configured
vehicle model against control/debug's Theta^) and the observer's V^c and phi^c. Needs the
optional ``plots`` extra (matplotlib); everything is read back from the file, never from memory.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from nodes.common import current, vehicle_params, wrap
from nodes.math.control import theta
from nodes.report import read_topics

NS = 1_000_000_000
TOPICS = ("truth/state", "control/debug", "thrusters/state", "thrusters/cmd", "nav/current")


def _times(messages: list[dict], epoch: int) -> np.ndarray:
    return np.array([(m["stamp"]["sec"] * NS + m["stamp"]["nsec"] - epoch) / NS for m in messages])


def _column(messages: list[dict], key: str) -> np.ndarray:
    return np.array([m[key] for m in messages], dtype=float)


def _supervisor(stack: Mapping[str, Any]) -> Mapping[str, Any]:
    return next((s for n, s in stack["nodes"].items() if s.get("type", n) == "supervisor"), {})


def series(stack: Mapping[str, Any], path: Path) -> dict[str, dict[str, np.ndarray]]:
    """The signals of every figure, by figure, as arrays against run time [s]."""
    data = read_topics(Path(path), TOPICS)
    truth = data["truth/state"]
    if not truth:
        return {}
    epoch = truth[0]["stamp"]["sec"] * NS + truth[0]["stamp"]["nsec"]
    _, phi_c, _, _ = current(stack)
    out: dict[str, dict[str, np.ndarray]] = {
        "truth": {
            "t": _times(truth, epoch),
            **{k: _column(truth, k) for k in ("x", "y", "psi", "u_r", "v_r", "r")},
        }
    }
    psi = out["truth"]["psi"]
    out["truth"]["heading_error"] = np.array([wrap(p - phi_c + math.pi) for p in psi])
    debug = data["control/debug"]
    if debug:
        true_theta = np.array(theta(vehicle_params(stack)))
        theta_hat = np.array([m["theta_hat"] for m in debug], dtype=float)
        out["debug"] = {
            "t": _times(debug, epoch),
            "e": _column(debug, "e"),
            "beta": _column(debug, "beta"),
            "theta_error": np.linalg.norm(theta_hat - true_theta, axis=1),
            "theta_error_rel": np.linalg.norm((theta_hat - true_theta) / true_theta, axis=1),
        }
    forces = data["thrusters/state"] or data["thrusters/cmd"]
    if forces:
        out["forces"] = {
            "t": _times(forces, epoch),
            "tau_u": _column(forces, "tau_u"),
            "tau_r": _column(forces, "tau_r"),
        }
    cur = data["nav/current"]
    if cur:
        out["current"] = {
            "t": _times(cur, epoch),
            "V_c": _column(cur, "V_c"),
            "phi_c": _column(cur, "phi_c"),
        }
    return out


def write_all(stack: Mapping[str, Any], path: Path, folder: Path) -> list[Path]:
    """Write the PNGs of one run into ``folder``; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = series(stack, path)
    if not s:
        return []
    folder.mkdir(parents=True, exist_ok=True)
    V_c, phi_c, vcx, vcy = current(stack)
    sup = _supervisor(stack)
    name = stack.get("name", "run")
    written: list[Path] = []

    def save(fig: Any, stem: str) -> None:
        fig.tight_layout()
        target = folder / f"{stem}.png"
        fig.savefig(target, dpi=90)
        plt.close(fig)
        written.append(target)

    truth = s["truth"]
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    ax.plot(truth["y"], truth["x"], color="tab:blue", lw=1.2, label="trajectory (truth)")
    points = sup.get("waypoints", [])
    radii = [*(sup.get("epsilon") or []), sup.get("arrive_radius", 1.0)]
    for i, (p, r) in enumerate(zip(points, radii, strict=False)):
        ax.add_patch(plt.Circle((p[1], p[0]), r, fill=False, color="tab:gray", ls="--", lw=0.8))
        ax.plot(p[1], p[0], "k+", ms=6)
        ax.annotate(str(i + 1), (p[1], p[0]), textcoords="offset points", xytext=(4, 4), size=7)
    if V_c > 0:
        x0, y0 = truth["x"][0], truth["y"][0]
        scale = 50.0
        ax.annotate(
            "",
            xy=(y0 + scale * vcy, x0 + scale * vcx),
            xytext=(y0, x0),
            arrowprops={"arrowstyle": "->", "color": "tab:green", "lw": 1.5},
        )
        ax.text(y0, x0 - 4, f"current {V_c:g} m/s", color="tab:green", size=8)
    ax.set_xlabel("y (east) [m]")
    ax.set_ylabel("x (north) [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(f"{name}: xy trajectory (Fig. 4 / 9)")
    ax.legend(loc="best", fontsize=8)
    save(fig, "xy")

    fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for ax, key, unit in zip(axes, ("u_r", "v_r", "r"), ("m/s", "m/s", "rad/s"), strict=True):
        ax.plot(truth["t"], truth[key], lw=1)
        ax.set_ylabel(f"{key} [{unit}]")
        ax.grid(alpha=0.3)
    if V_c > 0:
        axes[0].axhline(V_c, color="tab:red", ls="--", lw=0.8, label="Vc")
        axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(f"{name}: relative velocities (Fig. 5 / 10)")
    save(fig, "velocities")

    rows = [("heading_error", "psi - phi_c + pi [rad]", truth["t"], truth["heading_error"])]
    if "debug" in s:
        d = s["debug"]
        rows = [("e", "e [m]", d["t"], d["e"]), ("beta", "beta [rad]", d["t"], d["beta"]), *rows]
    fig, axes = plt.subplots(len(rows), 1, figsize=(7, 2 * len(rows)), sharex=True, squeeze=False)
    for ax, (_, label, t, v) in zip(axes[:, 0], rows, strict=True):
        ax.plot(t, v, lw=1)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    axes[0, 0].set_title(f"{name}: errors (Fig. 6 / 11)")
    save(fig, "errors")

    def stacked(
        t: Any,
        rows: list[tuple[Any, str]],
        title: str,
        stem: str,
        refs: tuple[tuple[int, float, str], ...] = (),
    ) -> None:
        """One panel per (values, label) against t; refs: (panel, value, label) dashed lines."""
        fig, axes = plt.subplots(len(rows), 1, figsize=(7, 2.25 * len(rows)), sharex=True,
                                 squeeze=False)  # fmt: skip
        for ax, (values, label) in zip(axes[:, 0], rows, strict=True):
            ax.plot(t, values, lw=1)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        for panel, value, label in refs:
            axes[panel, 0].axhline(value, color="tab:red", ls="--", lw=0.8, label=label)
            axes[panel, 0].legend(fontsize=8)
        axes[-1, 0].set_xlabel("t [s]")
        axes[0, 0].set_title(f"{name}: {title}")
        save(fig, stem)

    if "forces" in s:
        f = s["forces"]
        rows = [(f["tau_u"], "tau_u [N]"), (f["tau_r"], "tau_r [N m]")]
        stacked(f["t"], rows, "applied forces (Fig. 7 / 12)", "forces")
    if "debug" in s:
        d = s["debug"]
        rows = [(d["theta_error"], "||Theta~||"), (d["theta_error_rel"], "||Theta~ / Theta||")]
        stacked(d["t"], rows, "parameter estimation error (Fig. 8 / 13)", "theta_error")
    if "current" in s:
        c = s["current"]
        refs = ((0, V_c, "Vc"), (1, phi_c, "phi_c")) if V_c > 0 else ()
        rows = [(c["V_c"], "V^c [m/s]"), (c["phi_c"], "phi^c [rad]")]
        stacked(c["t"], rows, "current estimate (Fig. 8 / 14)", "current", refs)
    return written
