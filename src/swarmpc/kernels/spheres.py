"""Compiled (numba) rows of spheres: tangent planes of keep-out spheres (the paper formulation's
linearisation, eqs. 20-21), the safe formulation's obstacle and sensed-vehicle planes and the
terminal braking rows, and the layouts of rows made per thing and prediction step.

The NumPy expression they replace (``constraints.linearize``):

    normal = (point - center) / |point - center|  (rows <= 1e-9: (1, 0, 0));  offset = normal . center + distance

Elementwise the same operations in the same order, except that the three-term dots are summed left
to right here (a difference of an ulp or so; the tests compare against NumPy at 1e-12 relative).
"""

from __future__ import annotations

import numpy as np
from . import jit
from .planes import TINY


@jit
def per_step_layout(horizon, ids, kind):
    """The layout of rows made per thing (sensed vehicle, obstacle) and prediction step: steps
    1..horizon for each of ``ids``, all of ``kind``, no look-ahead, the thing's id as source
    (:class:`~.constraints.HalfSpaces`' step, kind, lead, source)."""
    n = ids.shape[0] * horizon
    step, kinds, source = np.empty(n, np.int64), np.full(n, kind, np.int64), np.empty(n, np.int64)
    for a in range(ids.shape[0]):
        for h in range(horizon):
            step[a * horizon + h], source[a * horizon + h] = h + 1, ids[a]
    return step, kinds, np.zeros(n), source


@jit
def braking_layout(index, tau, horizon, kind):
    """The layout of :func:`braking_rows`' rows for the obstacles tracked as ``index`` (two rows
    each, all at step ``horizon``, of ``kind``): look-ahead ``tau`` on the first of each pair, 0 on
    the second; source 2 index + which row, or -1 for all when an obstacle is untracked."""
    m = index.shape[0]
    lead, source = np.zeros(2 * m), np.full(2 * m, -1, np.int64)
    lead[:m] = tau
    if m and index.min() >= 0:
        source[:m], source[m:] = 2 * index, 2 * index + 1
    return np.full(2 * m, horizon, np.int64), np.full(2 * m, kind, np.int64), lead, source


@jit
def tangent_rows(points, center, distance):
    """Tangent half-spaces of keep-out spheres ``center`` (m, 3), radius ``distance`` (m,), seen from
    ``points`` (m, 3): normal (m, 3) unit, offset (m,)."""
    m = points.shape[0]
    normal = np.empty((m, 3))
    offset = np.empty(m)
    for i in range(m):
        cx, cy, cz = center[i, 0], center[i, 1], center[i, 2]
        dx, dy, dz = points[i, 0] - cx, points[i, 1] - cy, points[i, 2] - cz
        norm = np.sqrt(dx * dx + dy * dy + dz * dz)
        if norm > TINY:
            nx, ny, nz = dx / norm, dy / norm, dz / norm
        else:
            nx, ny, nz = 1.0, 0.0, 0.0
        normal[i, 0], normal[i, 1], normal[i, 2] = nx, ny, nz
        offset[i] = (nx * cx + ny * cy + nz * cz) + distance[i]
    return normal, offset


@jit
def obstacle_rows(center0, velocity, radii, radius, ts, eps, around):
    """Tangent planes of the tightened keep-out spheres of M sensed obstacles (``avoidance.obstacle_planes``):
    obstacle m at h = 1..H is predicted at center0[m] + (h ts) velocity[m] with radius
    (radii[m] + radius) + eps[h-1], seen from around[h-1] (around (H, 3)).
    Returns normal (M H, 3), offset (M H), obstacle-major."""
    n_obs, horizon = center0.shape[0], around.shape[0]
    normal = np.empty((n_obs * horizon, 3))
    offset = np.empty(n_obs * horizon)
    for m in range(n_obs):
        base = radii[m] + radius + 0.0  # as obstacle_keepouts (margin 0) evaluated it
        for h in range(horizon):
            t = (h + 1) * ts
            cx, cy, cz = center0[m, 0] + t * velocity[m, 0], center0[m, 1] + t * velocity[m, 1], \
                center0[m, 2] + t * velocity[m, 2]
            i = m * horizon + h
            nx, ny, nz = _unit(around[h, 0] - cx, around[h, 1] - cy, around[h, 2] - cz, 1.0, 0.0, 0.0)
            normal[i, 0], normal[i, 1], normal[i, 2] = nx, ny, nz
            offset[i] = (nx * cx + ny * cy + nz * cz) + (base + eps[h])
    return normal, offset


@jit(inline="always")
def _unit(dx, dy, dz, fx, fy, fz):
    """(dx, dy, dz) / its length, or the fallback (fx, fy, fz) (a unit vector) for length <= TINY."""
    norm = np.sqrt(dx * dx + dy * dy + dz * dz)
    if norm > TINY:
        return dx / norm, dy / norm, dz / norm
    return fx, fy, fz


@jit
def braking_rows(tail, center0, velocity, radii, radius, ts, horizon, eps_end, decel, jerk, lag, centred):
    """The braking rows of ``avoidance.braking_planes`` (see there) for M sensed obstacles: from the
    last three plan points ``tail`` (3, 3), the end velocity, acceleration and look-ahead tau, then
    per obstacle the plane tangent to its keep-out sphere at t_{k+Hp} (radius (radii + radius) +
    eps_end) nearest to the braking segment. Returns tau (NaN below 1 mm/s: no rows), normal (2M, 3),
    offset (2M,): each plane twice (end point, and end point + tau v)."""
    n_obs = center0.shape[0]
    vx, vy = (tail[2, 0] - tail[1, 0]) / ts, (tail[2, 1] - tail[1, 1]) / ts
    speed = np.hypot(vx, vy)
    normal = np.empty((2 * n_obs, 3))
    offset = np.empty(2 * n_obs)
    if speed < 1e-3:
        return np.nan, normal[:0], offset[:0]
    px, py = (tail[1, 0] - tail[0, 0]) / ts, (tail[1, 1] - tail[0, 1]) / ts
    accel = ((vx - px) * vx + (vy - py) * vy) / (ts * speed)
    a = max(accel, 0.0)  # Braking.distance
    t_r = lag + (a + decel) / jerk
    v1 = speed + a * t_r
    tau = (speed * t_r + 0.5 * a * t_r * t_r + v1 * v1 / (2.0 * decel)) / speed
    sx, sy, sz = tau * vx, tau * vy, tau * 0.0
    seg2 = sx * sx + sy * sy + sz * sz
    t_end = horizon * ts
    ex, ey, ez = tail[2, 0], tail[2, 1], tail[2, 2]
    for m in range(n_obs):
        cx, cy, cz = center0[m, 0] + t_end * velocity[m, 0], center0[m, 1] + t_end * velocity[m, 1], \
            center0[m, 2] + t_end * velocity[m, 2]
        along = min(max(((cx - ex) * sx + (cy - ey) * sy + (cz - ez) * sz) / seg2, 0.0), 1.0)
        ax, ay, az = ex + along * sx - cx, ey + along * sy - cy, ez + along * sz - cz
        if np.hypot(ax, ay) < centred:  # through the centre's vertical: pass on the left
            ax, ay, az = -vy / speed, vx / speed, 0.0 / speed
        nx, ny, nz = _unit(ax, ay, az, 1.0, 0.0, 0.0)
        off = (nx * cx + ny * cy + nz * cz) + ((radii[m] + radius) + eps_end)
        for i in (m, n_obs + m):
            normal[i, 0], normal[i, 1], normal[i, 2] = nx, ny, nz
            offset[i] = off
    return tau, normal, offset


@jit
def sensed_rows(positions, velocities, radii, times, eps, drift, around):
    """Tangent planes of the keep-out spheres of vehicles known only from sensing (``avoidance.
    sensed_agent_keepouts`` linearised by ``constraints.linearize``): vehicle a at h = 1..H is
    predicted at positions[a] + times[h-1] velocities[a] with radius radii[a] + eps[h-1] +
    drift[h-1], seen from around[h-1]. Returns normal (n H, 3), offset (n H), vehicle-major."""
    n, horizon = positions.shape[0], around.shape[0]
    normal = np.empty((n * horizon, 3))
    offset = np.empty(n * horizon)
    for a in range(n):
        for h in range(horizon):
            t = times[h]
            cx, cy, cz = positions[a, 0] + t * velocities[a, 0], positions[a, 1] + t * velocities[a, 1], \
                positions[a, 2] + t * velocities[a, 2]
            i = a * horizon + h
            nx, ny, nz = _unit(around[h, 0] - cx, around[h, 1] - cy, around[h, 2] - cz, 1.0, 0.0, 0.0)
            normal[i, 0], normal[i, 1], normal[i, 2] = nx, ny, nz
            offset[i] = (nx * cx + ny * cy + nz * cz) + (radii[a] + eps[h] + drift[h])
    return normal, offset
