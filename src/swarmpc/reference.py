"""Reference trajectories shared by all agents: position and velocity as functions of time.

Types (``[reference] type = ...``, see ``scenario/schema.py`` for the exact formulas):
``line``, ``spiral`` (the paper's two cases), ``hover`` (a fixed point), ``lemniscate`` (a
figure eight of Gerono in the x-y plane) and ``waypoints`` (a C1 piecewise cubic through given
points at given times, holding the first point before and the last point after).
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from .kernels.reference import _spiral_grid

from .scenario.schema import (
    HoverReference,
    LemniscateReference,
    LineReference,
    SpiralReference,
    WaypointsReference,
)

if TYPE_CHECKING:
    from scipy.interpolate import CubicHermiteSpline

ReferenceSpec = LineReference | SpiralReference | HoverReference | LemniscateReference | WaypointsReference


def waypoint_spline(times: np.ndarray, points: np.ndarray) -> CubicHermiteSpline:
    """Piecewise cubic Hermite interpolant of ``points`` (n, 3) at ``times`` (n,), per axis.

    Slopes at inner points are PCHIP's (Fritsch-Carlson: shape-preserving, no overshoot between
    two points); the slopes at the first and last point are zero, so holding the end points
    outside [times[0], times[-1]] keeps the velocity continuous.
    """
    from scipy.interpolate import CubicHermiteSpline, PchipInterpolator  # (only waypoint references need SciPy)

    times = np.asarray(times, dtype=float)
    points = np.asarray(points, dtype=float)
    slopes = PchipInterpolator(times, points, axis=0).derivative()(times)
    slopes[0] = 0.0
    slopes[-1] = 0.0
    return CubicHermiteSpline(times, points, slopes, axis=0)


#: Control steps tabulated at once by :meth:`Reference.on_grid`.
GRID_BLOCK = 64


class Reference:
    """A reference p_d(t) with its velocity; both vectorised over t.

    ``position(t)`` and ``velocity(t)`` take t of shape (T,) (s; a scalar is read as (1,)) and
    return (T, 3) (m, m/s). ``offset`` (3,) m is added to every position (an agent's
    ``[[agents]] offset``); velocities are unchanged.
    """

    def __init__(self, config: ReferenceSpec, offset=(0.0, 0.0, 0.0)) -> None:
        self.config = config
        self.offset = tuple(float(v) for v in offset)
        self._offset = np.asarray(self.offset)  # read-only use: added to positions
        self._spline = (waypoint_spline(config.times, config.points) if isinstance(config, WaypointsReference)
                        else None)
        self._block: tuple | None = None  # on_grid's table: ((dt, n), first step, positions, velocities)

    def __repr__(self) -> str:
        return f"Reference({self.config!r}, offset={self.offset})"

    def __eq__(self, other) -> bool:
        return isinstance(other, Reference) and (self.config, self.offset) == (other.config, other.offset)

    __hash__ = None  # type: ignore[assignment]  (equal by value, mutable cache)

    def with_offset(self, offset) -> "Reference":
        """The same reference shifted by ``offset`` (3,) m."""
        return Reference(self.config, tuple(offset))

    def position(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return self._position(t) + self._offset

    def position_velocity(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``position(t), velocity(t)`` in one call (a spiral's cosines and sines computed once)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        c = self.config
        trig = _spiral_trig(c, t) if isinstance(c, SpiralReference) else None
        return self._position(t, trig) + self._offset, self._velocity(t, trig)

    def on_grid(self, t0: float, dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """``position_velocity(t0 + dt * arange(n))`` (row 0 at t0 exactly), read-only: the
        controllers ask for their reference on the control-step grid t0 = k dt, so it is
        tabulated for :data:`GRID_BLOCK` steps at a time (each step's times t0 + dt j as
        :meth:`_grid` evaluates them)."""
        k = round(t0 / dt)
        if k * dt != t0 or k < 0:  # off the grid: evaluated alone
            pos, vel = self._grid(np.array([float(t0)]), dt, n)
            return _read_only(pos[0] + self._offset), _read_only(vel[0])
        block = self._block
        if block is None or block[0] != (dt, n) or not 0 <= k - block[1] < GRID_BLOCK:
            first = k - k % GRID_BLOCK
            t_first = np.arange(first, first + GRID_BLOCK) * float(dt)  # k dt, as float(k) * dt
            pos, vel = self._grid(t_first, float(dt), int(n))
            block = self._block = (dt, n), first, _read_only(pos + self._offset), _read_only(vel)
        return block[2][k - block[1]], block[3][k - block[1]]

    def _grid(self, t0: np.ndarray, dt: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (B, n, 3) at the times t0[b] + dt j, j = 0..n-1 (without offset)."""
        c = self.config
        if isinstance(c, SpiralReference):  # compiled: the same formulas per time
            return _spiral_grid(t0, float(dt), int(n), float(c.center[0]), float(c.center[1]), float(c.radius),
                                float(c.z0), float(c.climb_rate), float(c.omega), float(c.phase))
        t = (t0[:, None] + dt * _steps(n)).reshape(-1)  # t0[b] + (dt j): elementwise as for one step
        return self._position(t).reshape(t0.size, n, 3), self._velocity(t).reshape(t0.size, n, 3)

    def _position(self, t: np.ndarray, trig: tuple | None = None) -> np.ndarray:
        c = self.config
        if isinstance(c, LineReference):
            return np.asarray(c.start) + np.outer(t, c.velocity)
        if isinstance(c, SpiralReference):
            cos, sin = _spiral_trig(c, t) if trig is None else trig
            return _columns(c.center[0] + c.radius * cos, c.center[1] + c.radius * sin, c.z0 + c.climb_rate * t)
        if isinstance(c, HoverReference):
            return np.tile(np.asarray(c.position, dtype=float), (t.size, 1))
        if isinstance(c, LemniscateReference):
            ang = c.omega * t
            return _columns(c.center[0] + c.size * np.sin(ang), c.center[1] + 0.5 * c.size * np.sin(2.0 * ang),
                            float(c.center[2]))
        if isinstance(c, WaypointsReference):
            tc = np.clip(t, c.times[0], c.times[-1])  # hold the end points outside the times
            return self._spline(tc)
        raise TypeError(f"unknown reference {type(c).__name__}")

    def velocity(self, t: np.ndarray) -> np.ndarray:
        return self._velocity(np.atleast_1d(np.asarray(t, dtype=float)))

    def _velocity(self, t: np.ndarray, trig: tuple | None = None) -> np.ndarray:
        c = self.config
        if isinstance(c, LineReference):
            return np.tile(np.asarray(c.velocity, dtype=float), (t.size, 1))
        if isinstance(c, SpiralReference):
            cos, sin = _spiral_trig(c, t) if trig is None else trig
            return _columns(-c.radius * c.omega * sin, c.radius * c.omega * cos, c.climb_rate)
        if isinstance(c, HoverReference):
            return np.zeros((t.size, 3))
        if isinstance(c, LemniscateReference):
            ang = c.omega * t
            return _columns(c.size * c.omega * np.cos(ang), c.size * c.omega * np.cos(2.0 * ang), 0.0)
        if isinstance(c, WaypointsReference):
            inside = (t >= c.times[0]) & (t <= c.times[-1])
            out = np.zeros((t.size, 3))
            if inside.any():
                out[inside] = self._spline(t[inside], 1)
            return out
        raise TypeError(f"unknown reference {type(c).__name__}")


@lru_cache(maxsize=16)
def _steps(n: int) -> np.ndarray:
    """0.0, 1.0, .., n - 1 (read-only)."""
    out = np.arange(n, dtype=float)
    out.setflags(write=False)
    return out


def _columns(x: np.ndarray, y: np.ndarray, z) -> np.ndarray:
    """(T, 3) from three columns (z may be a scalar, broadcast), as np.column_stack made it."""
    out = np.empty((x.size, 3))
    out[:, 0], out[:, 1], out[:, 2] = x, y, z
    return out


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _spiral_trig(c: SpiralReference, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of the spiral's angle omega t + phase."""
    ang = c.omega * t + c.phase
    return np.cos(ang), np.sin(ang)
