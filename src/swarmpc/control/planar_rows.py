"""Compiled assembly of the planar MPC's half-space and speed rows (:meth:`PlanarMPC._halfspace_rows`,
:meth:`PlanarMPC._speed_rows`).

The NumPy expressions it replaces, for rows i with h = step_i - 1,

    sens  = gain * (sp[h] + lead[:, None] * sv[h])                 (m, Hc)
    A[:, :Hc], A[:, Hc:2Hc] = normal[:, :1] * sens, normal[:, 1:2] * sens
    A[i, column(kind_i, step_i)] = weight(kind_i, step_i)
    free  = free_p[h] + lead[:, None] * free_v[h]                   (m, 2)
    lower = offset - normal[:, 2] * z_plan[h] - einsum("ij,ij->i", normal[:, :2], free)

are all elementwise except the two-term dot, which einsum sums from 0 in index order and adds
to its zeroed output; the loop below does the same operations in the same order, so the rows
are the same to the bit (tests/test_speed_glue.py keeps the NumPy code as the reference). The
speed rows likewise: A = -d_x * (gain sv[h]) | -d_y * (gain sv[h]), lower = bound + einsum(d, v_free[h]).
"""

from __future__ import annotations

import numpy as np
from numba import njit


def slack_tables(weight_of, column_of, horizon: int, n_kinds: int) -> tuple[np.ndarray, np.ndarray]:
    """(n_kinds, horizon + 1) tables of each row's slack weight and slack column by (kind, step),
    evaluated with the MPC's own vectorised functions (elementwise, so the same values)."""
    steps = np.tile(np.arange(horizon + 1), n_kinds)
    kinds = np.repeat(np.arange(n_kinds), horizon + 1)
    weight = np.asarray(weight_of(steps, kinds), dtype=float).reshape(n_kinds, horizon + 1)
    column = np.asarray(column_of(steps, kinds), dtype=np.int64).reshape(n_kinds, horizon + 1)
    return weight, column


@njit(cache=True)
def halfspace_rows(step, normal, offset, kind, lead, gain, sp, sv, free_p, free_v, z_plan, weight, column,
                   rows, lower):
    """Write the rows (into ``rows``, zeroed beforehand) and their lower bounds (``lower``)."""
    hc = sp.shape[1]
    for i in range(step.shape[0]):
        h = step[i] - 1
        ld, nx, ny = lead[i], normal[i, 0], normal[i, 1]
        for j in range(hc):
            s = gain * (sp[h, j] + ld * sv[h, j])
            rows[i, j] = nx * s
            rows[i, hc + j] = ny * s
        rows[i, column[kind[i], step[i]]] = weight[kind[i], step[i]]
        f0 = free_p[h, 0] + ld * free_v[h, 0]
        f1 = free_p[h, 1] + ld * free_v[h, 1]
        dot = 0.0
        dot += nx * f0
        dot += ny * f1
        lower[i] = (offset[i] - normal[i, 2] * z_plan[h]) - (dot + 0.0)


@njit(cache=True)
def speed_rows(gain, d, h, sv_h, bound, free_v, slack_col, rows, lower):
    """Write the speed rows (directions d (m, 2) at steps h (m,), sv_h = sv[h]) into ``rows``
    (zeroed beforehand) and ``lower``."""
    hc = sv_h.shape[1]
    for i in range(h.shape[0]):
        nx, ny = -d[i, 0], -d[i, 1]
        for j in range(hc):
            s = gain * sv_h[i, j]
            rows[i, j] = nx * s
            rows[i, hc + j] = ny * s
        rows[i, slack_col] = 1.0
        dot = 0.0
        dot += d[i, 0] * free_v[h[i], 0]
        dot += d[i, 1] * free_v[h[i], 1]
        lower[i] = bound + (dot + 0.0)
