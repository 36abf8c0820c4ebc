"""The thruster backend interface, and the emulated backend behind it.

A backend moves thrusters and says what they do; it knows nothing of commands, arming policy,
watchdogs or e-stops, which live in the node (nodes/thrusters.py) so every backend gets the
same safety. Every call takes the run time ``t`` [s] from the node: backends never read a
clock of their own, so link timeouts and heartbeats follow the run's clock. The node
chooses and builds its backend (``make_backend`` in nodes/thrusters.py): the hardware backends
(serial_backend.py, mavlink_backend.py) build on this module, which knows none of them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import ClassVar

from nodes.math import thrusters as thr


@dataclass(frozen=True)
class BackendTelemetry:
    """What the thrusters report, converted to SI: thrust [N] estimated per thruster.

    ``armed`` is the device's own armed flag, ``faults`` the names of its active fault bits;
    ``setpoint`` is what was last sent (µs, rpm or N), ``rpm`` [rev/min], ``current`` [A] and
    ``voltage`` [V] are None when the backend has no such reading. ``counters`` holds link
    statistics (frames, crc_errors, malformed, link_losses, reconnects, ...).
    """

    thrust: tuple[float, ...]
    armed: bool
    faults: tuple[str, ...] = ()
    setpoint: tuple[float, ...] = ()
    rpm: tuple[float, ...] | None = None
    current: tuple[float, ...] | None = None
    voltage: float | None = None
    counters: Mapping[str, int] = field(default_factory=dict)


class ThrusterBackend(ABC):
    """One set of thrusters (left then right) behind a link.

    Call order in each node step: ``service(t)`` (keep the link: read what arrived, send
    heartbeats, reconnect), then ``arm``/``disarm`` if the node decided so, then
    ``set_thrust(t, thrust)``, then ``read_telemetry()`` for what to publish.
    """

    name: ClassVar[str]
    hardware: ClassVar[bool] = True
    """True when the backend moves real hardware: disarmed at start, wall clock only."""

    def __init__(self, n_thrusters: int = 2) -> None:
        self.n = n_thrusters

    @abstractmethod
    def limits(self) -> list[tuple[float, float]]:
        """Per thruster, the (most negative, most positive) thrust it can give [N]."""

    @abstractmethod
    def service(self, t: float) -> None:
        """Keep the link: open or reopen it, read telemetry, send heartbeats; never raises."""

    @abstractmethod
    def is_connected(self) -> bool:
        """True while the device is there and talking."""

    @abstractmethod
    def arm(self, t: float) -> None:
        """Ask the device to arm (and to clear latched faults)."""

    @abstractmethod
    def disarm(self, t: float) -> None:
        """Ask the device to disarm."""

    @abstractmethod
    def set_thrust(self, t: float, thrust: Sequence[float]) -> None:
        """Command ``thrust`` [N] per thruster, already limited by the node."""

    @abstractmethod
    def read_telemetry(self) -> BackendTelemetry:
        """The latest telemetry (estimated thrust through the inverse thrust map)."""

    def set_watchdog(self, seconds: float) -> None:  # noqa: B027 - most devices have none
        """The node's command watchdog [s], for a device that can time out on its own."""

    def not_ready(self) -> str | None:
        """Why the device must not be armed now (a sentence), or None when it may."""
        return None

    def checking(self) -> bool:
        """True while ``not_ready`` is a passing state (checks still running), not a fault."""
        return False

    def refusal(self) -> str | None:
        """The device's refusal of the last arm or disarm, once (then None), in its words."""
        return None

    def close(self) -> None:  # noqa: B027 - a backend with nothing to release needs no close
        """Zero thrust, disarm and release the link; called once at shutdown."""


class EmulatedBackend(ThrusterBackend):
    """The simulated thruster pair of nodes/math/thrusters.py: saturation and first-order lag.

    Nothing to connect to; always connected, never faults. It starts armed (it moves nothing
    real) but obeys disarm, arm and e-stop like the hardware backends.
    """

    name = "emulated"
    hardware = False

    def __init__(self, params: thr.ThrusterParams, dt: float) -> None:
        super().__init__(2)
        self.params = params
        self.dt = dt
        self.state = thr.ThrusterState()
        self.armed = True
        self._setpoint: tuple[float, ...] = (0.0, 0.0)

    def limits(self) -> list[tuple[float, float]]:
        limit = self.params.thrust_max
        return [(-limit, limit)] * 2

    def service(self, t: float) -> None:
        """Nothing to keep: the emulated pair is always there."""

    def is_connected(self) -> bool:
        return True

    def arm(self, t: float) -> None:
        self.armed = True

    def disarm(self, t: float) -> None:
        self.armed = False

    def set_thrust(self, t: float, thrust: Sequence[float]) -> None:
        """Advance the lag by one node period towards ``thrust`` (zero while disarmed)."""
        F_l, F_r = (thrust[0], thrust[1]) if self.armed else (0.0, 0.0)
        self._setpoint = (F_l, F_r)
        params = self.params
        F_l_sat = thr.saturate(F_l, params)[0]
        F_r_sat = thr.saturate(F_r, params)[0]
        self.state = thr.respond(self.state, F_l_sat, F_r_sat, self.dt, params)

    def read_telemetry(self) -> BackendTelemetry:
        return BackendTelemetry(
            thrust=(self.state.F_l, self.state.F_r), armed=self.armed, setpoint=self._setpoint
        )
