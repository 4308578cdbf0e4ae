"""Compiled assembly of the planar MPC's QP (:meth:`PlanarMPC._assemble`): free responses, cost,
input, half-space and speed rows in one call (:func:`planar_qp`), with the presolve that leaves
out rows the move bounds already imply, and the plan of a solution (:func:`planar_plan`).

The rows are those of the NumPy expressions they replaced, for rows i with h = step_i - 1,

    sens  = gain * (sp[h] + lead[:, None] * sv[h])                 (m, Hc)
    A[:, :Hc], A[:, Hc:2Hc] = normal[:, :1] * sens, normal[:, 1:2] * sens
    A[i, column(kind_i, step_i)] = weight(kind_i, step_i)
    free  = free_p[h] + lead[:, None] * free_v[h]                   (m, 2)
    lower = offset - normal[:, 2] * z_plan[h] - einsum("ij,ij->i", normal[:, :2], free)

and the speed rows A = -d_x * (gain sv[h]) | -d_y * (gain sv[h]), lower = bound + einsum(d, v_free[h]);
tests/test_planar_kernel.py keeps that NumPy code (and the cost's) as the reference, to rounding.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from . import jit

from .prediction import _free_response, axis_plan
from .packed import item, mat, vec
from .tracking import axis_terms_into


def slack_tables(weight_of, column_of, horizon: int, n_kinds: int) -> tuple[np.ndarray, np.ndarray]:
    """(n_kinds, horizon + 1) tables of each row's slack weight and slack column by (kind, step),
    evaluated with the MPC's own vectorised functions (elementwise, so the same values)."""
    steps = np.tile(np.arange(horizon + 1), n_kinds)
    kinds = np.repeat(np.arange(n_kinds), horizon + 1)
    weight = np.asarray(weight_of(steps, kinds), dtype=float).reshape(n_kinds, horizon + 1)
    column = np.asarray(column_of(steps, kinds), dtype=np.int64).reshape(n_kinds, horizon + 1)
    return weight, column


@jit
def halfspace_rows(step, normal, offset, kind, lead, source, src_base, gain, sp, sv, free_p, free_v, z_plan, weight,
                   column, delta, rows, lower, keys, key0):
    """Write the rows that can be active (into ``rows``, compacted in order, each row zeroed first)
    and their lower bounds (``lower``); returns how many can be active. Rows past the room in
    ``rows`` are counted, not written: the caller then tries again with more room.

    A row a^T x >= lower is left out when every x in the box |moves| <= ``delta``, slacks >= 0
    meets it: min_box a^T x = -delta |beta| (|n_x| + |n_y|) sum_j |Sp[h, j] + lead Sv[h, j]| >= lower + 1e-9
    (the slack's coefficient is a weight >= 0: its minimum is at s = 0). The same test as
    :func:`drop_implied_rows`, in O(Hc) per row instead of writing it first. ``keys``: what each
    written row stands for, for the solver's warm start, plus ``key0``: with ``src_base`` (one
    entry per kind, the first key of that kind's rows; empty: none), (kind, source, step) as
    src_base[kind] + source (Hp + 1) + step; else the row's index i."""
    hc = sp.shape[1]
    by_source = src_base.shape[0] > 0
    room = rows.shape[0]
    kept = 0
    for i in range(step.shape[0]):
        h = step[i] - 1
        ld, nx, ny = lead[i], normal[i, 0], normal[i, 1]
        f0 = free_p[h, 0] + ld * free_v[h, 0]
        f1 = free_p[h, 1] + ld * free_v[h, 1]
        dot = 0.0
        dot += nx * f0
        dot += ny * f1
        low_i = (offset[i] - normal[i, 2] * z_plan[h]) - (dot + 0.0)
        reach = 0.0
        for j in range(hc):
            reach += abs(sp[h, j] + ld * sv[h, j])
        if -delta * abs(gain) * (abs(nx) + abs(ny)) * reach >= low_i + 1e-9:
            continue
        if kept >= room:  # no room: count it only
            kept += 1
            continue
        for j in range(rows.shape[1]):
            rows[kept, j] = 0.0
        for j in range(hc):
            s = gain * (sp[h, j] + ld * sv[h, j])
            rows[kept, j] = nx * s
            rows[kept, hc + j] = ny * s
        rows[kept, column[kind[i], step[i]]] = weight[kind[i], step[i]]
        lower[kept] = low_i
        keys[kept] = key0 + (src_base[kind[i]] + source[i] * (free_p.shape[0] + 1) + step[i] if by_source else i)
        kept += 1
    return kept


@jit
def speed_rows(gain, d, h, sv_h, bound, free_v, slack_col, rows, lower):
    """Write the speed rows (directions d (m, 2) at steps h (m,), sv_h = sv[h]) into ``rows``
    (each row zeroed first) and ``lower``."""
    hc = sv_h.shape[1]
    for i in range(h.shape[0]):
        for j in range(rows.shape[1]):
            rows[i, j] = 0.0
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


PlanarConstants = namedtuple("PlanarConstants", (
    "fr_ts", "fr_steps", "fr_v_prev", "fr_v_meas", "fr_p_prev", "fr_p_meas", "fr_gamma_p",  # free response
    "sp", "sv", "gram", "gram_c", "q1", "q2", "r", "qc",  # prediction (7) and cost (17)
    "slack_h", "slack_f", "cum", "reach", "slack_w", "slack_c",  # slack penalties, input rows, slack tables
    "spd_d", "spd_h", "spd_sv", "spd_bound", "spd_col",  # speed rows
    "lb", "ub", "src_count", "src_base",  # bounds of x, the rows' key layout
    "move_bound"))  # |Δu| bound of every move, delta (Table IV)
"""The x-y MPC's constants by name (:func:`planar_constants` unpacks them from :mod:`.packed`)."""


@jit
def planar_constants(f, i, lay):
    """:attr:`PlanarMPC._consts <swarmpc.control.planar.PlanarMPC>` unpacked (:mod:`.packed`): the
    free response's constants (:meth:`~swarmpc.dynamics.prediction.CondensedAxis.response_constants`),
    sp, sv, the two Gram matrices, q1, q2, r, qc, the slack penalties (quadratic, linear), the
    input rows, the reach, the slack tables, the speed rows' constants, lb, ub, and the key layout."""
    return PlanarConstants(item(f, lay, 0), vec(f, lay, 1), vec(f, lay, 2), vec(f, lay, 3), vec(f, lay, 4),
                           vec(f, lay, 5), vec(f, lay, 6), mat(f, lay, 7), mat(f, lay, 8), mat(f, lay, 9),
                           mat(f, lay, 10), item(f, lay, 11), item(f, lay, 12), item(f, lay, 13), item(f, lay, 14),
                           vec(f, lay, 15), vec(f, lay, 16), mat(f, lay, 17), vec(f, lay, 18), mat(f, lay, 19),
                           mat(i, lay, 20), mat(f, lay, 21), vec(i, lay, 22), mat(f, lay, 23), item(f, lay, 24),
                           item(i, lay, 25), vec(f, lay, 26), vec(f, lay, 27), vec(i, lay, 28), vec(i, lay, 29),
                           item(f, lay, 30))


@jit
def planar_qp(pos_xy, vel_xy, u_prev, u_meas, gain, bound, ref_p, ref_v, previous, z_plan,
              hs_step, hs_normal, hs_offset, hs_kind, hs_lead, hs_source, consts,
              hess, lin, a, lower, upper, keys, free_p, free_v):
    """The whole x-y QP of :meth:`PlanarMPC.update` in one call, into ``hess`` (n, n) and ``lin``
    (n,) (zeroed here), and ``a`` (2 Hc + m + m_speed, n; its rows are zeroed as they are written,
    the rows past the kept ones are left as they were) and ``lower``/``upper``; the free responses
    into ``free_p``/``free_v`` (Hp, 2). ``previous``: the previous plan (Hp, 2 or more), of which
    the x and y columns are read. ``consts``: the MPC's constant arrays and weights,
    :class:`~.packed.Packed` (its ``args``) in the order :func:`planar_constants` unpacks them.

    - free response per axis (eqs. 14-15 with all moves zero, :func:`~swarmpc.dynamics.prediction._free_response`);
    - cost (17) per axis: H = 2 beta^2 (q1 Sp^T Sp + q2 Sv^T Sv) + 2 r I (``gram`` is the weighted Gram
      matrix), f = 2 beta (q1 Sp^T e_p + q2 Sv^T e_v), plus the plan-consistency term q_c |P - P_prev|^2
      when qc > 0 (``gram_c`` = q_c Sp^T Sp), plus the slack penalties on the diagonal;
    - rows: cumulative moves within the input bound (or back towards it at the fastest rate when
      u(k-1) is outside it), the half-spaces (:func:`halfspace_rows`), the speed rows (:func:`speed_rows`);
      the half-space and speed rows that the bounds lb <= x <= ub already imply are left out
      (:func:`halfspace_rows`, :func:`drop_implied_rows`). Returns the
      number of rows kept (the first ones of ``a``; when ``a`` has too few rows for them, minus
      the number it needs) and the size of the key space: ``keys`` gets what each kept row stands
      for (input rows, then half-space rows by (kind, source, step) when every row's source is in
      0..src_count[kind]-1, keyed from src_base[kind] on, else by index, then speed rows), the
      same key for the same row from step to step, for DAQP's warm start.
    """
    (fr_ts, fr_steps, fr_v_prev, fr_v_meas, fr_p_prev, fr_p_meas, fr_gamma_p, sp, sv, gram, gram_c, q1, q2, r, qc,
     slack_h, slack_f, cum, reach, slack_w, slack_c, spd_d, spd_h, spd_sv, spd_bound, spd_col, lb, ub, src_count,
     src_base, move_bound) = planar_constants(*consts)
    hp, hc = sp.shape
    hess[:, :] = 0.0
    lin[:] = 0.0
    for ax in range(2):
        p, v = _free_response(pos_xy[ax], vel_xy[ax], u_prev[ax], u_meas[ax], gain, 0.0, fr_ts, fr_steps,
                              fr_v_prev, fr_v_meas, fr_p_prev, fr_p_meas, fr_gamma_p)
        for i in range(hp):
            free_p[i, ax] = p[i]
            free_v[i, ax] = v[i]
    err_p = np.empty(hp)
    err_v = np.empty(hp)
    for ax in range(2):
        for i in range(hp):
            err_p[i] = free_p[i, ax] - ref_p[i, ax]
            err_v[i] = free_v[i, ax] - ref_v[i, ax]
        axis_terms_into(gain, sp, sv, gram, r, err_p, err_v, q1, q2, hess, lin, ax * hc)
        if qc > 0.0:
            for i in range(hp):
                err_p[i] = free_p[i, ax] - previous[i, ax]
                err_v[i] = 0.0
            axis_terms_into(gain, sp, sv, gram_c, 0.0, err_p, err_v, qc, 0.0, hess, lin, ax * hc)
    for s in range(slack_h.shape[0]):
        hess[2 * hc + s, 2 * hc + s] = slack_h[s]
        lin[2 * hc + s] = slack_f[s]
    for ax in range(2):
        u = u_prev[ax]
        for i in range(hc):
            row = ax * hc + i
            for j in range(a.shape[1]):
                a[row, j] = 0.0
            for j in range(i + 1):
                a[row, ax * hc + j] = cum[i, j]
            lower[row] = min(-bound, u + reach[i]) - u
            upper[row] = max(bound, u - reach[i]) - u
    n_in, n_hs = 2 * hc, hs_step.shape[0]
    for i in range(n_in):
        keys[i] = i
    n_kinds = src_count.shape[0]
    by_source = n_kinds > 0  # keys by (kind, source, step) when every row says what it is about
    for i in range(n_hs):
        if not (0 <= hs_kind[i] < n_kinds and 0 <= hs_source[i] < src_count[hs_kind[i]]):
            by_source = False
    hs_keys = (src_base[n_kinds - 1] + src_count[n_kinds - 1] * (hp + 1)) if by_source else n_hs
    m = n_in + halfspace_rows(hs_step, hs_normal, hs_offset, hs_kind, hs_lead, hs_source,
                              src_base if by_source else src_base[:0], gain, sp, sv, free_p, free_v, z_plan, slack_w,
                              slack_c, move_bound, a[n_in:], lower[n_in:], keys[n_in:], n_in)
    n_speed = spd_h.shape[0]
    if m + n_speed > a.shape[0]:  # not enough room for the rows: say how many (negative)
        return -(m + n_speed), n_in + hs_keys + n_speed
    speed_rows(gain, spd_d, spd_h, spd_sv, spd_bound, free_v, spd_col, a[m:m + n_speed], lower[m:m + n_speed])
    for i in range(n_speed):
        keys[m + i] = n_in + hs_keys + i
    kept = drop_implied_rows(a[:m + n_speed], lower, lb, ub, m, keys)
    for i in range(n_in, kept):
        upper[i] = np.inf
    return kept, n_in + hs_keys + n_speed


@jit
def drop_implied_rows(a, lower, lb, ub, first, keys):
    """Presolve: remove the rows i >= ``first`` of a x >= lower that every x in the box
    lb <= x <= ub meets, min_box a_i^T x = sum_j min(a_ij lb_j, a_ij ub_j) >= lower_i + 1e-9
    (the rows are compacted in place, keeping their order, and ``keys`` with them; returns how
    many rows remain).
    Such a row can never be active, so the QP's optimum is the same without it; in a packed swarm
    most far neighbours' and obstacles' rows are of this kind (48 % of the rows on Case 1, 89 %
    with 100 agents 1 m apart), and DAQP's work grows with the number of rows."""
    n = a.shape[1]
    kept = first
    for i in range(first, a.shape[0]):
        low = 0.0
        for j in range(n):
            aij = a[i, j]
            low += min(aij * lb[j], aij * ub[j])
        if low >= lower[i] + 1e-9:
            continue
        if kept != i:
            for j in range(n):
                a[kept, j] = a[i, j]
            lower[kept] = lower[i]
            keys[kept] = keys[i]
        kept += 1
    return kept


@jit
def planar_plan(x, gain, sp, sv, free_p, free_v, z_plan):
    """The plan of decision x: positions (Hp, 3) (z from the altitude plan) and velocities (Hp, 2)
    (:func:`planar_plan_into` new arrays)."""
    hp = sp.shape[0]
    pos = np.empty((hp, 3))
    vel = np.empty((hp, 2))
    planar_plan_into(x, gain, sp, sv, free_p, free_v, z_plan, pos, vel)
    return pos, vel


@jit
def planar_plan_into(x, gain, sp, sv, free_p, free_v, z_plan, pos, vel):
    """The plan of decision x into ``pos`` (Hp, 3) (z from the altitude plan) and ``vel`` (Hp, 2),
    per axis P = P_free + beta Sp ΔU (eqs. 14-15, :func:`~swarmpc.dynamics.prediction.axis_plan`)."""
    hp, hc = sp.shape
    for ax in range(2):
        p, v = axis_plan(x[ax * hc:(ax + 1) * hc], gain, sp, sv, free_p[:, ax], free_v[:, ax])
        for i in range(hp):
            pos[i, ax] = p[i]
            vel[i, ax] = v[i]
    for i in range(hp):
        pos[i, 2] = z_plan[i]


@jit
def planar_input(u_prev, x, hc, bound, slacks, u_out):
    """u(k) = u(k-1) + Δu(k) of decision x into ``u_out`` (2,), within |u| <= ``bound`` or, when
    u(k-1) lies outside it (the bound shrank), within |u(k-1)|: back towards it at the allowed
    rate. Returns the largest slack used (at least 0) and the near slack used, of the slacks at
    ``slacks`` (the indices of s_agent, s_obstacle and s_near in x)."""
    ux, uy = u_prev[0], u_prev[1]
    lim = max(bound, abs(ux), abs(uy))
    u_out[0] = min(max(ux + x[0], -lim), lim)
    u_out[1] = min(max(uy + x[hc], -lim), lim)
    near = x[slacks[2]]
    return max(x[slacks[0]], x[slacks[1]], near, 0.0), max(near, 0.0)


@jit
def scratch_size(n, hp):
    """Floats of :func:`scratch_views`' buffer."""
    return n * n + n + 4 * hp


@jit
def scratch_views(buf, n, hp):
    """:func:`planar_qp`'s fixed-size outputs as views of one buffer (one argument instead of
    four for a compiled call): hess (n, n), lin (n,), free_p, free_v (Hp, 2)."""
    hess = buf[:n * n].reshape((n, n))
    lin = buf[n * n:n * n + n]
    o = n * n + n
    return hess, lin, buf[o:o + 2 * hp].reshape((hp, 2)), buf[o + 2 * hp:o + 4 * hp].reshape((hp, 2))


@jit
def row_views(buf, n):
    """:func:`planar_qp`'s rows as views of one buffer of R (n + 2) floats: a (R, n), lower, upper (R,)."""
    rows = buf.shape[0] // (n + 2)
    return buf[:rows * n].reshape((rows, n)), buf[rows * n:rows * (n + 1)], buf[rows * (n + 1):rows * (n + 2)]
