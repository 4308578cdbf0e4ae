"""One step's avoidance rows of the safe formulation after the separating planes, joined in one
place for both steps (the compiled one, :func:`~.cascade.cascade_step`, and the reference step's
:meth:`~swarmpc.control.agent.AgentController.constraints`): the obstacles' tangent planes (as
:func:`~.avoidance.obstacle_planes`), the tangent planes of the vehicles sensed but not covered by
a plane (as :func:`~.avoidance.sensed_planes`), and the braking rows (as
:func:`~.avoidance.braking_planes`), through the kernels those functions call.

Rows travel as :class:`~.constraints.HalfSpaces`' fields in order: (step, normal, offset, kind,
lead, source). Sensed obstacles travel as one (M, 8) array, :func:`stacked_obstacles`.
"""

from __future__ import annotations

import numpy as np
from . import jit

from .spheres import braking_layout, braking_rows, obstacle_rows, per_step_layout, sensed_rows
from ..coordination.constraints import Kind

_AGENT, _OBSTACLE, _BRAKING = int(Kind.AGENT), int(Kind.OBSTACLE), int(Kind.BRAKING)
#: columns of :func:`stacked_obstacles`' array: centre (3), velocity (3), radius, index
CENTER, VELOCITY, RADIUS, INDEX = slice(0, 3), slice(3, 6), 6, 7
NO_OBSTACLES = np.zeros((0, 8))


def stacked_obstacles(sensed) -> np.ndarray:
    """The sensed obstacles (``SensedObstacle``s) as one (M, 8) array: centre, velocity, radius
    and the index it is tracked by (-1: untracked), one row each (one argument for a compiled call)."""
    if not sensed:
        return NO_OBSTACLES
    out = np.empty((len(sensed), 8))
    for m, o in enumerate(sensed):
        out[m, CENTER], out[m, VELOCITY], out[m, RADIUS], out[m, INDEX] = o.center, o.velocity, o.radius, o.index
    return out


@jit
def _append(rows, step, normal, offset, kind, lead, source):
    """``rows`` followed by the given rows (as ``HalfSpaces.concat`` joins row sets)."""
    m, k = rows[0].shape[0], step.shape[0]
    total = m + k
    out = (np.empty(total, np.int64), np.empty((total, 3)), np.empty(total), np.empty(total, np.int64),
           np.empty(total), np.empty(total, np.int64))
    o_step, o_normal, o_offset, o_kind, o_lead, o_source = out
    o_step[:m], o_normal[:m], o_offset[:m], o_kind[:m], o_lead[:m], o_source[:m] = rows
    o_step[m:], o_normal[m:], o_offset[m:], o_kind[m:], o_lead[m:], o_source[m:] = (step, normal, offset, kind, lead,
                                                                                     source)
    return out


@jit
def obstacle_columns(obstacles):
    """:func:`stacked_obstacles`' array as centres (M, 3), velocities (M, 3), radii (M,) and the
    indices they are tracked by (M,), each an array of its own."""
    index = np.empty(obstacles.shape[0], np.int64)
    for m in range(obstacles.shape[0]):
        index[m] = int(obstacles[m, INDEX])
    return (np.ascontiguousarray(obstacles[:, 0:3]), np.ascontiguousarray(obstacles[:, 3:6]),
            np.ascontiguousarray(obstacles[:, RADIUS]), index)


@jit
def safe_rows(planes, unplanned, sensed_ids, sensed_p, sensed_v, sensed_radius, obstacles, around, tail, consts):
    """The step's rows after the separating planes ``planes``: the obstacles' (``obstacles``:
    :func:`stacked_obstacles`), the sensed vehicles' marked ``unplanned`` (ids, positions,
    velocities, their radius), and the braking rows (from ``tail``, the own previous plan's last
    three points), seen from ``around`` (Hp, 3). ``consts``: the own radius, Ts, h Ts, eps(h) and
    the drift bound at h = 1..Hp for the sensed vehicles, eps(h) at h = 1..Hp for the obstacles,
    eps(Hp), whether braking rows are asked for, and the braking model (deceleration, jerk, lag,
    the centring tolerance). Returns the rows, and how many are the sensed vehicles' and the
    obstacles' (not the braking rows)."""
    radius, ts, s_times, s_eps, s_drift, o_eps, eps_end, braking, decel, jerk, lag, centred = consts
    horizon = around.shape[0]
    rows = planes
    n_obs = obstacles.shape[0]
    centers, velocities, radii, index = obstacle_columns(obstacles)
    if n_obs:
        normal, offset = obstacle_rows(centers, velocities, radii, radius, ts, o_eps, around)
        step, kind, lead, source = per_step_layout(horizon, index, _OBSTACLE)
        rows = _append(rows, step, normal, offset, kind, lead, source)
    idx = np.nonzero(unplanned)[0]
    n_sensed = idx.shape[0]
    if n_sensed:
        normal, offset = sensed_rows(sensed_p[idx], sensed_v[idx], np.full(n_sensed, radius + sensed_radius),
                                     s_times, s_eps, s_drift, around)
        step, kind, lead, source = per_step_layout(horizon, sensed_ids[idx], _AGENT)
        rows = _append(rows, step, normal, offset, kind, lead, source)
    if n_obs and braking:
        tau, normal, offset = braking_rows(tail, centers, velocities, radii, radius, ts, horizon, eps_end, decel, jerk,
                                           lag, centred)
        if tau == tau:  # (NaN: nearly standing, no rows)
            step, kind, lead, source = braking_layout(index, tau, horizon, _BRAKING)
            rows = _append(rows, step, normal, offset, kind, lead, source)
    return rows, n_sensed * horizon, n_obs * horizon
