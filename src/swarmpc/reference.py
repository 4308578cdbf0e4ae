"""Reference trajectories shared by all agents: position and velocity as functions of time."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .scenario.schema import LineReference, SpiralReference


@dataclass(frozen=True)
class Reference:
    """A reference p_d(t) with its velocity; both vectorised over t.

    ``position(t)`` and ``velocity(t)`` take t of shape (T,) (s) and return (T, 3) (m, m/s).
    """

    config: LineReference | SpiralReference

    def position(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        c = self.config
        if isinstance(c, LineReference):
            return np.asarray(c.start) + np.outer(t, c.velocity)
        ang = c.omega * t + c.phase
        return np.column_stack(
            (
                c.center[0] + c.radius * np.cos(ang),
                c.center[1] + c.radius * np.sin(ang),
                c.z0 + c.climb_rate * t,
            )
        )

    def velocity(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        c = self.config
        if isinstance(c, LineReference):
            return np.tile(np.asarray(c.velocity, dtype=float), (t.size, 1))
        ang = c.omega * t + c.phase
        return np.column_stack(
            (
                -c.radius * c.omega * np.sin(ang),
                c.radius * c.omega * np.cos(ang),
                np.full(t.size, c.climb_rate),
            )
        )
