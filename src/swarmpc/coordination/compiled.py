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
def separating_rows(own, slot, own_r, other, msg_r, senders, me, ages, eps, first, a_max, ts, cap):
    """Rows of the separating planes for p neighbours and m = H - first prediction steps each.

    own (q, H, 3): the own plans of the q distinct plan steps used; slot (p,): which of them each
    neighbour pairs with; own_r (q,) their radii. other (p H, 3): the neighbours' plans; msg_r (p,);
    senders (p,) and me: the indices (the fallback normal's sign); ages (p,) in steps (the drift
    bound dev = min(0.5 a_max (age ts)^2, cap)); eps (m,): the tightening of rows first+1..H.
    Returns normal (p m, 3), offset (p m)."""
    p, horizon = slot.shape[0], own.shape[1]
    m = horizon - first
    normal = np.empty((p * m, 3))
    offset = np.empty(p * m)
    for a in range(p):
        q = slot[a]
        ri, rj = own_r[q], msg_r[a]
        share = rj / (ri + rj)
        t = ages[a] * ts
        extra = ri + min(0.5 * a_max * t * t, cap)
        sign = 1.0 if me < senders[a] else -1.0
        base = a * horizon
        for h in range(m):
            row = a * m + h
            ox, oy, oz = other[base + first + h, 0], other[base + first + h, 1], other[base + first + h, 2]
            dx, dy, dz = own[q, first + h, 0] - ox, own[q, first + h, 1] - oy, own[q, first + h, 2] - oz
            norm = np.sqrt(dx * dx + dy * dy + dz * dz)
            if norm > TINY:
                nx, ny, nz = dx / norm, dy / norm, dz / norm
            else:  # coincident plans: a deterministic normal both agents derive
                nx, ny, nz = sign, 0.0, 0.0
            normal[row, 0], normal[row, 1], normal[row, 2] = nx, ny, nz
            gap = nx * dx + ny * dy + nz * dz
            offset[row] = (nx * ox + ny * oy + nz * oz) + gap * share + extra + eps[h]
    return normal, offset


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
