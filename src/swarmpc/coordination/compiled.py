"""Compiled (numba) arithmetic of the avoidance rows: separating planes between agents' plans and
tangent planes of keep-out spheres, over stacked arrays (one call per agent-step instead of a
dozen small NumPy calls).

The NumPy expressions they replace (``avoidance.separating_planes`` before, ``constraints.linearize``):

    diff   = own - other                                (p m, 3)
    normal = diff / |diff|      (rows with |diff| <= 1e-9: (sign, 0, 0), sign by index order)
    gap    = normal . diff
    offset = normal . other + gap * share + (r_i + dev(age)) + eps(step)

    normal = (point - center) / |point - center|  (rows <= 1e-9: (1, 0, 0));  offset = normal . center + distance

Elementwise the same operations in the same order, except that the three-term dots are summed left
to right here (NumPy's einsum may pair them differently: a difference of an ulp or so; the tests
compare against the NumPy expressions at 1e-12 relative).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: rows shorter than this are degenerate (the direction is replaced by a fixed one)
TINY = 1e-9


@njit(cache=True)
def _plan_point(plans, start, length, row):
    """Row ``row`` of the plan at plans[start : start + length], extrapolated past its end as
    ``PlanMessage.positions_at`` does (the last velocity and acceleration held: e steps past the
    end add e v + e (e + 1) / 2 a; a plan of fewer than three points holds its last point)."""
    last = length - 1
    if row <= last or last < 2:
        i = start + min(row, last)
        return plans[i, 0], plans[i, 1], plans[i, 2]
    e = float(row - last)
    c = 0.5 * e * (e + 1.0)
    i = start + last
    return _extrapolated(plans, i, 0, e, c), _extrapolated(plans, i, 1, e, c), _extrapolated(plans, i, 2, e, c)


@njit(cache=True, inline="always")
def _extrapolated(plans, i, k, e, c):
    v = plans[i, k] - plans[i - 1, k]
    a = v - (plans[i - 1, k] - plans[i - 2, k])
    return plans[i, k] + e * v + c * a


@njit(cache=True)
def separating_rows(plans, start, length, msg_step, msg_r, senders, own, own_start, own_length, own_step, own_r,
                    me, step, horizon, first, max_age, eps, a_max, ts, cap):
    """Rows of the separating planes with every usable neighbour plan, at prediction steps
    first+1..horizon (m = horizon - first per neighbour).

    plans (sum of lengths, 3): the neighbours' plans stacked, plan a at rows start[a] ..
    start[a] + length[a] - 1, made at msg_step[a], radius msg_r[a], sender senders[a]; own the
    same for the own plans of the steps own_step (radius own_r). A neighbour is used when its plan
    is at most ``max_age`` steps old (age = step - 1 - s) and the own plan of the same s is there;
    the rows take both plans at t_{step+h} (extrapolated past their ends), the drift bound
    dev = min(0.5 a_max (age ts)^2, cap) and eps (m,), the tightening of those steps.
    Returns used (p,) bool, normal (used m, 3), offset (used m)."""
    p, q = msg_step.shape[0], own_step.shape[0]
    m = horizon - first
    pair = np.full(p, -1)
    count = 0
    for a in range(p):
        if step - 1 - msg_step[a] <= max_age:
            for b in range(q):
                if own_step[b] == msg_step[a]:
                    pair[a] = b
                    count += 1
                    break
    normal = np.empty((count * m, 3))
    offset = np.empty(count * m)
    row = 0
    for a in range(p):
        b = pair[a]
        if b < 0:
            continue
        ri, rj = own_r[b], msg_r[a]
        share = rj / (ri + rj)
        t = (step - 1 - msg_step[a]) * ts
        extra = ri + min(0.5 * a_max * t * t, cap)
        sign = 1.0 if me < senders[a] else -1.0
        shift = step - msg_step[a]  # the same for both plans
        for h in range(m):
            ix, iy, iz = _plan_point(own, own_start[b], own_length[b], shift + first + h + 1)
            ox, oy, oz = _plan_point(plans, start[a], length[a], shift + first + h + 1)
            dx, dy, dz = ix - ox, iy - oy, iz - oz
            norm = np.sqrt(dx * dx + dy * dy + dz * dz)
            if norm > TINY:
                nx, ny, nz = dx / norm, dy / norm, dz / norm
            else:  # coincident plans: a deterministic normal both agents derive
                nx, ny, nz = sign, 0.0, 0.0
            normal[row, 0], normal[row, 1], normal[row, 2] = nx, ny, nz
            gap = nx * dx + ny * dy + nz * dz
            offset[row] = (nx * ox + ny * oy + nz * oz) + gap * share + extra + eps[h]
            row += 1
    return pair >= 0, normal, offset


@njit(cache=True)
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
