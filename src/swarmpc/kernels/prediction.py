"""The condensed prediction's kernels (eq. 7): free responses and plans of one axis."""

from __future__ import annotations

import numpy as np
from . import jit


@jit
def _free_response(p0, v0, u_prev, u_meas, beta, gamma, ts, steps, v_prev, v_meas, p_prev, p_meas, gamma_p):
    """Kernel of :meth:`CondensedAxis.free_response` (same operations, same order, per element)."""
    n = steps.shape[0]
    p = np.empty(n)
    v = np.empty(n)
    tv = ts * v0
    tg = ts * gamma
    for i in range(n):
        v[i] = v0 + beta * (u_prev * v_prev[i] + u_meas * v_meas[i]) + gamma * steps[i]
        p[i] = p0 + tv * steps[i] + beta * (u_prev * p_prev[i] + u_meas * p_meas[i]) + tg * gamma_p[i]
    return p, v


@jit
def axis_plan(moves, beta, sp, sv, p_free, v_free):
    """Positions and velocities (Hp,) of one axis for moves (Hc,): P = P_free + beta Sp ΔU (eq. 7)."""
    hp, hc = sp.shape
    pos = np.empty(hp)
    vel = np.empty(hp)
    for i in range(hp):
        dp = 0.0
        dv = 0.0
        for j in range(hc):
            dp += sp[i, j] * moves[j]
            dv += sv[i, j] * moves[j]
        pos[i] = p_free[i] + beta * dp
        vel[i] = v_free[i] + beta * dv
    return pos, vel

