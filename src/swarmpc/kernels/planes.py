"""Compiled (numba) arithmetic of the separating planes between agents' plans, over stacked
arrays (one call per agent-step instead of a dozen small NumPy calls), with the crossing rule's
turn, terminal braking row and far gap; the rows of spheres (obstacles, sensed vehicles,
keep-outs) are in :mod:`.spheres`.

The NumPy expressions they replace (``avoidance.separating_planes`` before):

    diff   = own - other                                (p m, 3)
    normal = diff / |diff|      (rows with |diff| <= 1e-9: (sign, 0, 0), sign by index order)
    gap    = normal . diff
    offset = normal . other + gap * share + r_i + eps(step)

Elementwise the same operations in the same order, except that the three-term dots are summed left
to right here (NumPy's einsum may pair them differently: a difference of an ulp or so; the tests
compare against the NumPy expressions at 1e-12 relative).
"""

from __future__ import annotations

import numpy as np
from . import jit
from .window import plans_in

#: rows shorter than this are degenerate (the direction is replaced by a fixed one)
TINY = 1e-9

#: s: the longest look-ahead tau of a braking row between agents: a pair with a longer one keeps
#: the plain planes (an end speed near zero with the acceleration still turning makes
#: tau = d_stop / |v| unbounded and the row ill-conditioned; 3 s is about the stopping time from
#: the speed bound)
LOOKAHEAD_MAX = 3.0

#: m: a pair closes in when the braking displacements tau v of its plan ends shorten its gap by
#: more than this (agents that fly side by side, as on one reference, shorten it by little)
CLOSING = 0.5

#: steps over which the crossing rule's far gap grows from nothing (at h = WINDOW_LAST_STEP, the
#: last near row) to its full size
FAR_GAP_RAMP = 20

#: separating_rows' ``crossing`` when the rule is off: no turn (cos, sin), no braking model
NO_CROSSING = (1.0, 0.0, 0.0, 1.0, 0.0)

#: the last prediction step of the rows of a sender's older plan pairs (the plan window): the near
#: rows (h <= 5, control/planar.py's near slack), which carry the guarantee; the newest pair of
#: each sender has rows over the whole horizon
WINDOW_LAST_STEP = 5


@jit
def _braking_point(plans, start, length, row, ts, decel, jerk, lag):
    """The braking point of a plan at ``row`` (:func:`_plan_point` past its end): the point
    p + tau v, v the horizontal velocity over the last step, and tau (s) = d_stop / |v| by the
    braking model of :meth:`~swarmpc.coordination.avoidance.Braking.distance` (the acceleration
    along the motion from the last three points); tau = 0 below 1 mm/s.
    Returns x, y, z, tau."""
    x0, y0, _ = _plan_point(plans, start, length, row - 2)
    x1, y1, _ = _plan_point(plans, start, length, row - 1)
    x2, y2, z2 = _plan_point(plans, start, length, row)
    vx, vy = (x2 - x1) / ts, (y2 - y1) / ts
    speed = np.hypot(vx, vy)
    if speed < 1e-3:
        return x2, y2, z2, 0.0
    px, py = (x1 - x0) / ts, (y1 - y0) / ts
    a = max(((vx - px) * vx + (vy - py) * vy) / (ts * speed), 0.0)
    t_r = lag + (a + decel) / jerk
    v1 = speed + a * t_r
    tau = (speed * t_r + 0.5 * a * t_r * t_r + v1 * v1 / (2.0 * decel)) / speed
    return x2 + tau * vx, y2 + tau * vy, z2, tau


@jit
def _far_gap(own, own_start, own_length, plans, start, length, end, ts, decel, jerk, lag):
    """The crossing rule's far gap, m: the distance an agent needs to stop from half the pair's
    closing speed v_c at the plans' ends (row ``end``), by the braking model of
    :meth:`~swarmpc.coordination.braking.Braking.distance` (no acceleration): v t_r + v^2 / (2 a_b)
    with v = v_c / 2, t_r = lag + a_b / jerk; 0 for a pair that does not close in. Both agents of
    a pair compute it from the same plan pair."""
    ix, iy, _ = _plan_point(own, own_start, own_length, end)
    px, py, _ = _plan_point(own, own_start, own_length, end - 1)
    ox, oy, _ = _plan_point(plans, start, length, end)
    qx, qy, _ = _plan_point(plans, start, length, end - 1)
    dx, dy = ix - ox, iy - oy
    dist = np.hypot(dx, dy)
    if dist <= TINY:
        return 0.0
    closing = -(dx * ((ix - px) - (ox - qx)) + dy * ((iy - py) - (oy - qy))) / (dist * ts)
    if closing <= 0.0:
        return 0.0
    v = 0.5 * closing
    return v * (lag + decel / jerk) + v * v / (2.0 * decel)


@jit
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


@jit(inline="always")
def _extrapolated(plans, i, k, e, c):
    v = plans[i, k] - plans[i - 1, k]
    a = v - (plans[i - 1, k] - plans[i - 2, k])
    return plans[i, k] + e * v + c * a


@jit
def _layout(packed):
    """The plans stacked in ``packed`` (``PlanMessage.packed`` one after another): each one's first
    position row, length, step, radius and sender."""
    first, step = plans_in(packed)
    count = first.shape[0]
    start, length = np.empty(count, np.intp), np.empty(count, np.intp)
    radius, sender = np.empty(count), np.empty(count, np.intp)
    for a in range(count):
        row = first[a]
        length[a], sender[a], radius[a], start[a] = int(packed[row, 0]), int(packed[row, 2]), packed[row + 1, 0], row + 2
    return start, length, step, radius, sender


@jit
def separating_rows(others, own, me, step, horizon, first, max_age, eps, ts, crossing):
    """Rows of the separating planes with every usable neighbour plan, at prediction steps
    first+1..horizon (m = horizon - first per neighbour).

    others: the neighbours' plans stacked as ``PlanMessage.packed`` (plan a made at step s_a,
    radius r_a, sender j_a); own the same for the own plans kept (agent ``me``). A neighbour is
    used when its plan is at most ``max_age`` steps old (age = step - 1 - s) and the own plan of
    the same s is there (several plans of one sender make one plane each: the plan window of
    :func:`~.window.window_pairs`); the rows take both plans at t_{step+h} (extrapolated past their
    ends) and eps (m,), the tightening of those steps, whatever the pair's age: both agents of a
    pair meet the plane of a pair both hold, so its two rows add up to
    n^T (p_i - p_j) >= r_i + r_j + 2 eps without a margin for the age (docs/safety.md). ``ts``:
    the control period, s (the braking model's velocities).

    The newest plan used of each sender has rows at every step; its older ones (:func:`_row_counts`)
    at h <= WINDOW_LAST_STEP only.

    ``crossing`` (cos, sin, deceleration, jerk, lag) is the crossing-traffic rule (docs/safety.md):
    every normal is turned by the angle (cos, sin) about the vertical, the same way for both agents
    (a right-hand rule: agents pressing on a plane slide round each other); and with a deceleration
    > 0 the row at h = horizon of a pair whose plan ends close in (their braking displacements
    tau v shorten the gap by more than CLOSING; both tau at most LOOKAHEAD_MAX) is a terminal braking row: the plane separates the two plans' braking
    points p(Hp) + tau v(Hp) (:func:`_braking_point`) and the row keeps p_i(Hp) + tau_i v_i(Hp)
    on the agent's side (look-ahead tau_i), so a pair's plans end where both can still stop apart. ``NO_CROSSING``: the plain planes.
    Returns used (p,) bool, how many are used, normal (rows, 3), offset (rows,), and each row's
    look-ahead (rows,)."""
    turn_c, turn_s, decel, jerk, lag = crossing
    plans = others
    start, length, msg_step, msg_r, senders = _layout(others)
    own_start, own_length, own_step, own_r, _ = _layout(own)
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
    rows = _row_counts(pair >= 0, msg_step, senders, m, WINDOW_LAST_STEP - first)
    total = 0
    for a in range(p):
        total += rows[a]
    normal = np.empty((total, 3))
    offset = np.empty(total)
    lead = np.zeros(total)
    mine = np.empty((q, m, 3))  # the own plans at the rows' times, once per plan step s used
    for b in range(q):
        needed = False
        for a in range(p):
            needed = needed or pair[a] == b
        if not needed:
            continue
        shift = step - own_step[b]
        for h in range(m):
            mine[b, h, 0], mine[b, h, 1], mine[b, h, 2] = _plan_point(own, own_start[b], own_length[b],
                                                                      shift + first + h + 1)
    row = 0
    for a in range(p):
        b = pair[a]
        if b < 0:
            continue
        ri, rj = own_r[b], msg_r[a]
        share = rj / (ri + rj)
        extra = ri
        sign = 1.0 if me < senders[a] else -1.0
        shift = step - msg_step[a]  # the same for both plans
        end = shift + first + m  # the plans' row at h = horizon
        bix, biy, biz, box, boy, boz, tau, tau_j, closing = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False
        if decel > 0.0:
            bix, biy, biz, tau = _braking_point(own, own_start[b], own_length[b], end, ts, decel, jerk, lag)
            box, boy, boz, tau_j = _braking_point(plans, start[a], length[a], end, ts, decel, jerk, lag)
            ix, iy = mine[b, m - 1, 0], mine[b, m - 1, 1]
            ox, oy, _ = _plan_point(plans, start[a], length[a], end)
            # whether the braking displacements tau v shorten the pair's gap at the plans' ends (the
            # same sum, negated twice, for the neighbour: both make the same choice)
            gap = np.hypot(ix - ox, iy - oy)
            closing = ((ix - ox) * ((bix - ix) - (box - ox)) + (iy - oy) * ((biy - iy) - (boy - oy)) < -CLOSING * gap
                       and tau <= LOOKAHEAD_MAX and tau_j <= LOOKAHEAD_MAX)
        c, s = (turn_c, turn_s) if closing else (1.0, 0.0)
        far_gap = 0.0
        if decel > 0.0 and rows[a] > WINDOW_LAST_STEP - first:  # (an older pair's near rows have none)
            far_gap = _far_gap(own, own_start[b], own_length[b], plans, start[a], length[a], end, ts, decel, jerk,
                               lag)
        for h in range(rows[a]):
            ix, iy, iz = mine[b, h, 0], mine[b, h, 1], mine[b, h, 2]
            ox, oy, oz = _plan_point(plans, start[a], length[a], shift + first + h + 1)
            if closing and h == m - 1:  # the terminal braking row
                ix, iy, iz, ox, oy, oz, lead[row] = bix, biy, biz, box, boy, boz, tau
            dx, dy, dz = ix - ox, iy - oy, iz - oz
            norm = np.sqrt(dx * dx + dy * dy + dz * dz)
            if norm > TINY:
                nx, ny, nz = dx / norm, dy / norm, dz / norm
            else:  # coincident plans: a deterministic normal both agents derive
                nx, ny, nz = sign, 0.0, 0.0
            nx, ny = c * nx - s * ny, s * nx + c * ny
            normal[row, 0], normal[row, 1], normal[row, 2] = nx, ny, nz
            gap = nx * dx + ny * dy + nz * dz
            ramp = min(max(first + h + 1 - WINDOW_LAST_STEP, 0), FAR_GAP_RAMP) / FAR_GAP_RAMP
            offset[row] = (nx * ox + ny * oy + nz * oz) + gap * share + extra + eps[h] + far_gap * ramp
            row += 1
    return pair >= 0, count, normal, offset, lead


@jit
def _row_counts(used, steps, senders, full, near):
    """Rows of each plan (p,): ``full`` for the newest plan used of its sender, ``near`` (at most
    ``full``) for its older ones, 0 for a plan not used."""
    p = used.shape[0]
    rows = np.zeros(p, np.intp)
    for a in range(p):
        if not used[a]:
            continue
        newest = True
        for b in range(p):
            if used[b] and senders[b] == senders[a] and steps[b] > steps[a]:
                newest = False
                break
        rows[a] = full if newest else min(near, full)
    return rows


@jit
def plane_layout(others, used, first, horizon, sensed):
    """The rest of the rows :func:`separating_rows` made from the plans ``others`` it ``used``
    (``avoidance.separating_planes`` and the one-call agent step both take them from here): step
    (first..horizon per plan used), kind (0, AGENT) and source (the plan's sender; the look-ahead
    comes from :func:`separating_rows`); and
    which sensed neighbours (ids ``sensed``) are not among the senders used (a mask)."""
    _, _, msg_step, _, senders = _layout(others)
    m = horizon - first + 1
    rows = _row_counts(used, msg_step, senders, m, WINDOW_LAST_STEP - first + 1)
    count = 0
    for a in range(used.shape[0]):
        count += rows[a]
    step, kind = np.empty(count, np.int64), np.zeros(count, np.int64)
    source = np.empty(count, np.int64)
    row = 0
    for a in range(used.shape[0]):
        if used[a]:
            for h in range(rows[a]):
                step[row], source[row] = first + h, senders[a]
                row += 1
    unplanned = np.ones(sensed.shape[0], np.bool_)
    for i in range(sensed.shape[0]):
        for a in range(used.shape[0]):
            if used[a] and senders[a] == sensed[i]:
                unplanned[i] = False
    return step, kind, source, unplanned
