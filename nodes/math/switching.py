"""Way-point switching (30)-(32): the index sigma, the balls B_eps_i(p_i), transit vs final.

Indices are 0-based in code: ``sigma`` = (the paper's sigma) - 1, so way-point p_{i+1} of the
paper is ``waypoints[i]``. Radii: one per way-point (the last one is not used, as in (31)) or
one per way-point but the last.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Point = tuple[float, float]


def epsilon(radii: Sequence[float], n: int) -> tuple[float, ...]:
    """The ball radii eps_i, i < n, from a list of n - 1 or n positive radii [m]."""
    if len(radii) not in (n - 1, n):
        raise ValueError(
            f"epsilon: expected {n - 1} or {n} radii for {n} way-points, got {len(radii)}"
        )
    out = tuple(float(r) for r in radii[: n - 1])
    if any(not r > 0.0 for r in out):
        raise ValueError(f"epsilon: radii must be positive, got {list(out)}")
    return out


def eta(p: Point, i: int, waypoints: Sequence[Point], radii: Sequence[float]) -> int:
    """Transition function (31): i while p is outside B_eps_i(p_i), i + 1 once inside; n stays.

    0-based: the last index n - 1 is absorbing.
    """
    n = len(waypoints)
    if i >= n - 1:
        return n - 1
    px, py = waypoints[i]
    if math.hypot(p[0] - px, p[1] - py) <= radii[i]:
        return i + 1
    return i


def is_final(sigma: int, n: int) -> bool:
    """(32): the last way-point is the final point; the controller switches from (34) to (20)."""
    return sigma >= n - 1


@dataclass(frozen=True)
class Switching:
    """The switching signal sigma of (30) as explicit state, with its fixed way-points."""

    waypoints: tuple[Point, ...]
    radii: tuple[float, ...]
    sigma: int = 0

    @classmethod
    def create(cls, waypoints: Sequence[Sequence[float]], radii: Sequence[float]) -> Switching:
        """Check and freeze the way-points and radii; sigma starts at the first way-point."""
        pts = tuple((float(p[0]), float(p[1])) for p in waypoints)
        if not pts:
            raise ValueError("waypoints: need at least one point")
        return cls(pts, epsilon(radii, len(pts)), 0)

    @property
    def n(self) -> int:
        """Number of way-points n."""
        return len(self.waypoints)

    @property
    def final(self) -> bool:
        """True once sigma indexes the last point (final positioning, (20))."""
        return is_final(self.sigma, self.n)

    @property
    def p_sigma(self) -> Point:
        """The active way-point p_sigma."""
        return self.waypoints[self.sigma]

    def step(self, p: Point) -> Switching:
        """(30): sigma = eta(p, sigma^-); at most one transition per evaluation."""
        return Switching(self.waypoints, self.radii, eta(p, self.sigma, self.waypoints, self.radii))

    def distance(self, p: Point) -> float:
        """Distance [m] from p to the active way-point."""
        px, py = self.p_sigma
        return math.hypot(p[0] - px, p[1] - py)
