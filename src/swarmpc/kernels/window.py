"""The plan window's arithmetic (:class:`~swarmpc.coordination.window.PlanWindow` owns the arrays):
holding the plans an agent receives and choosing the plan pairs its separating planes use.

The arrays (``held``, a tuple in the order of :data:`WindowArrays`): ``plans`` (R, D, P, 3), plans as ``PlanMessage.packed``
(P = Hp + 3 rows: header and positions) by row r and slot s % D (D =
:data:`~swarmpc.coordination.window.DEPTH` steps): row :data:`OWN` the agent's own broadcasts,
the others one per sender; ``steps`` (R, D), the step of the plan in each slot (:data:`EMPTY`:
none); ``acks`` (R, D), what each received plan acknowledges of the own plans (``PlanMessage.heard``
of the receiver: the step of its newest plan the sender held, -1 when not known); ``info``
(R, 2), each row's sender (column :data:`SENDER`, -1: a free row) and the step of its newest plan
(:data:`NEWEST`); ``row_of`` (N,), the row of each sender (-1: none).
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from . import jit

#: The window's arrays (module docstring), as :class:`~swarmpc.coordination.window.PlanWindow`
#: holds them; the kernels take them as a plain tuple (numba checks a named tuple's type on each
#: call ~0.5 µs slower) and name them inside with ``WindowArrays(*held)``.
WindowArrays = namedtuple("WindowArrays", "plans steps acks info row_of")

#: a slot that holds no plan (older than any step)
EMPTY = -(1 << 62)

#: the columns of ``info``: a row's sender, the step of its newest plan held
SENDER, NEWEST = 0, 1

#: the row of the own plans
OWN = 0


@jit
def plans_in(packed):
    """The plans stacked in ``packed`` (``PlanMessage.packed`` one after another): each one's first
    row (its header) and step."""
    count, row = 0, 0
    while row < packed.shape[0]:
        count += 1
        row += int(packed[row, 0]) + 2
    first, step = np.empty(count, np.intp), np.empty(count, np.int64)
    row = 0
    for a in range(count):
        first[a], step[a] = row, int(packed[row, 1])
        row += int(packed[row, 0]) + 2
    return first, step


@jit
def _row_for(sender, held, oldest):
    """The row of ``sender``: its own, else a free one, else one whose plans are all older than
    ``oldest`` (its sender forgotten); -1 when every row is in use."""
    w = WindowArrays(*held)
    steps, acks, info, row_of = w.steps, w.acks, w.info, w.row_of
    if sender >= row_of.shape[0]:
        return -1
    if row_of[sender] >= 0:
        return row_of[sender]
    found = -1
    for r in range(OWN + 1, info.shape[0]):
        if info[r, SENDER] < 0:
            found = r
            break
    for r in range(OWN + 1, info.shape[0] if found < 0 else 0):
        if info[r, NEWEST] < oldest:  # (every plan of the row is older)
            row_of[info[r, SENDER]] = -1
            found = r
            break
    if found >= 0:
        info[found, SENDER], info[found, NEWEST], row_of[sender] = sender, EMPTY, found
        for d in range(steps.shape[1]):
            steps[found, d], acks[found, d] = EMPTY, -1
    return found


@jit
def hold(inbox, inbox_acks, held, oldest):
    """Keep the inbox's plans (``inbox``: stacked as ``PlanMessage.packed``; ``inbox_acks``: what
    each acknowledges of the own plans) in the window's arrays ``held``. False when a sender
    found no free row (the caller grows the arrays and calls again: what was written is kept)."""
    first, step = plans_in(inbox)
    return _hold(inbox, first, step, inbox_acks, held, oldest)


@jit
def _hold(inbox, first, step, inbox_acks, held, oldest):
    w = WindowArrays(*held)
    plans, steps, acks, info = w.plans, w.steps, w.acks, w.info
    depth, rows = steps.shape[1], plans.shape[2]
    for a in range(first.shape[0]):
        start = first[a]
        if int(inbox[start, 0]) + 2 != rows or int(inbox[start, 2]) == info[OWN, SENDER]:
            continue  # a plan of another length (used from the inbox only), or an own one
        r = _row_for(int(inbox[start, 2]), held, oldest)
        if r < 0:
            return False
        slot = step[a] % depth
        if steps[r, slot] != step[a]:
            plans[r, slot] = inbox[start:start + rows]
            steps[r, slot] = step[a]
        acks[r, slot] = inbox_acks[a]
        info[r, NEWEST] = max(info[r, NEWEST], step[a])
    return True


@jit
def _own_held(steps, s, newest_own, max_age):
    """Whether the own plan of step s is held (the own plans of the last ``max_age`` + 2 steps)."""
    return s >= newest_own - max_age - 1 and steps[OWN, s % steps.shape[1]] == s


@jit
def _pair_held(steps, r, t, newest_own, max_age):
    """Whether the plan pair of step t is held: row ``r``'s plan of t and the own plan of t."""
    return steps[r, t % steps.shape[1]] == t and _own_held(steps, t, newest_own, max_age)


@jit
def _known_common(r, newest, held, oldest, newest_own, max_age):
    """The newest step s whose plan pair the agent knows its neighbour (row ``r``, newest plan of
    step ``newest``) holds too: the newest plan held whose acknowledgement names an own plan of s
    that the agent holds, and whose own plan of s it holds; -1 when it knows of none (then every
    pair held is used). A sender's acknowledgements do not decrease from plan to plan."""
    w = WindowArrays(*held)
    steps, acks = w.steps, w.acks
    depth = steps.shape[1]
    for t in range(newest, min(oldest, newest) - 1, -1):  # the plans held, newest first
        if steps[r, t % depth] != t:
            continue
        s = acks[r, t % depth]
        if s < 0 or steps[r, s % depth] != s or (s < oldest and s != newest):
            continue
        if _own_held(steps, s, newest_own, max_age):
            return s
    return -1


@jit
def window_pairs(inbox, inbox_acks, held, max_age, keep):
    """What :func:`~.planes.separating_rows` takes: the received plans (the inbox's, then the older
    plans of each sender the window holds, newest first) and the own plans of their steps, each
    stacked as ``PlanMessage.packed``; and whether every sender found a row (else nothing is
    chosen: the caller grows the arrays and calls again).

    With ``keep`` the inbox's plans are held first (:func:`hold`), and per sender the older plans
    held are chosen down to the newest step s that the agent knows both hold the pair of
    (:func:`_known_common`), or through the whole window (the last ``max_age`` + 1 steps) when
    it knows of none: the newest pair both hold is never older than such an s, so both agents
    meet its plane whenever both directions of one step's exchange in the window arrived
    (docs/safety.md, "Lossy links"). Without ``keep``: the inbox's plans only."""
    w = WindowArrays(*held)
    plans, steps, info, row_of = w.plans, w.steps, w.info, w.row_of
    depth, rows = steps.shape[1], plans.shape[2]
    newest_own = info[OWN, NEWEST]
    oldest = newest_own - max_age
    first, step = plans_in(inbox)
    if keep and not _hold(inbox, first, step, inbox_acks, held, oldest):
        return False, inbox[:0], inbox[:0]
    n = first.shape[0]
    # per inbox plan, the oldest step of the older plans chosen (in the inbox's order, newest first
    # per sender): down to the newest pair known to be common, at most the window
    floor = np.full(n, step.max() + 1 if n else 0)
    count = 0
    for a in range(n if keep else 0):
        sender = int(inbox[first[a], 2])
        if int(inbox[first[a], 0]) + 2 != rows or row_of[sender] < 0:
            continue
        r = row_of[sender]
        floor[a] = max(_known_common(r, step[a], held, oldest, newest_own, max_age), oldest)
        for t in range(step[a] - 1, floor[a] - 1, -1):
            count += _pair_held(steps, r, t, newest_own, max_age)
    others = np.empty((inbox.shape[0] + count * rows, 3))
    others[:inbox.shape[0]] = inbox
    at = inbox.shape[0]
    wanted = np.zeros(depth, np.bool_)  # the own plans of the steps used (by slot)
    for a in range(n):
        if _own_held(steps, step[a], newest_own, max_age):
            wanted[step[a] % depth] = True
        if floor[a] > step[a]:
            continue
        r = row_of[int(inbox[first[a], 2])]
        for t in range(step[a] - 1, floor[a] - 1, -1):
            if _pair_held(steps, r, t, newest_own, max_age):
                others[at:at + rows] = plans[r, t % depth]
                at += rows
                wanted[t % depth] = True
    n_own = 0
    for d in range(depth):
        n_own += wanted[d]
    mine = np.empty((n_own * rows, 3))
    at = 0
    for s in range(newest_own, newest_own - depth, -1):  # newest first
        if wanted[s % depth] and steps[OWN, s % depth] == s:
            mine[at:at + rows] = plans[OWN, s % depth]
            at += rows
    return True, others, mine[:at]


@jit
def remember(packed, held):
    """Keep an own broadcast (``PlanMessage.packed``) in row :data:`OWN`; False when it is of
    another length than the window's plans."""
    w = WindowArrays(*held)
    plans, steps, info = w.plans, w.steps, w.info
    if packed.shape[0] != plans.shape[2]:
        return False
    s = int(packed[0, 1])
    slot = s % steps.shape[1]
    plans[OWN, slot] = packed
    steps[OWN, slot] = s
    info[OWN, NEWEST] = max(info[OWN, NEWEST], s)
    return True


@jit
def pairs_used(others, used, out):
    """Which plan pairs the planes used, per inbox plan a (the first ``out.shape[0] // 3`` plans
    of ``others``, one per sender): ``out[3a:3a+3]`` (int) =
    (sender, step s of the newest pair used, bit mask of the pairs used: bit d for the pair of
    s - d; 0 when none was). Returns whether older plans than the inbox's were stacked."""
    first, step = plans_in(others)
    n_inbox = out.shape[0] // 3
    for a in range(n_inbox):
        out[3 * a], out[3 * a + 1], out[3 * a + 2] = int(others[first[a], 2]), 0, 0
    for a in range(first.shape[0]):
        if not used[a]:
            continue
        sender = int(others[first[a], 2])
        for b in range(n_inbox):
            if out[3 * b] == sender:
                if out[3 * b + 2] == 0:  # the newest used (plans are stacked newest first per sender)
                    out[3 * b + 1], out[3 * b + 2] = step[a], 1
                else:
                    out[3 * b + 2] += 1 << (out[3 * b + 1] - step[a])
                break
    return first.shape[0] > n_inbox
