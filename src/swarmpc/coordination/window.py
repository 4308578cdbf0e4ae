"""The plan window: the plans an agent holds so that both agents of a pair meet the plane of a
plan pair both hold, under lost and late messages (docs/safety.md, "Lossy links").

An inbox shows only each sender's newest plan; the safe formulation's planes need the plan pairs
both agents of a pair hold, so each agent keeps, for the last ``MAX_PLAN_AGE`` + 1 steps, the
plans it received and its own broadcasts. They are kept in arrays (:mod:`swarmpc.kernels.window`
holds them and chooses the pairs in the same compiled call as the rows), not as messages, so a
step's choice costs no Python per plan held.
"""

from __future__ import annotations

import numpy as np

from ..kernels import window as kernel
from .messages import PairsUsed, PlanMessage

#: Plans older than this (control steps) are not used for planes; the neighbour is sensed instead.
#: 15 steps (0.3 s): the plan window's pairs need no margin for their age, and a window this long
#: still holds a common pair through bursts of lost messages (docs/safety.md, "Lossy links").
MAX_PLAN_AGE = 15

#: slots per sender (and for the own plans): the window's MAX_PLAN_AGE + 1 steps, the own plan one
#: step older than the window that acknowledgements may name, and one step of a sender ahead
DEPTH = MAX_PLAN_AGE + 3

#: the window's rows (one per sender) are made in multiples of this many (a row holds DEPTH plans)
ROWS_STEP = 8


class PlanWindow:
    """The plans one agent holds (arrays described in :mod:`swarmpc.kernels.window`).

    ``me``: the agent's index; ``agents``: how many agents there are (the senders' indices);
    ``plan_rows``: rows of a plan (Hp + 1); ``keep``: whether older plans are held at all (False:
    each neighbour's newest plan pair only, no acknowledgements: the formulation without the
    window, for comparison)."""

    def __init__(self, me: int, agents: int, plan_rows: int, keep: bool = True) -> None:
        self.me, self.keep = me, keep
        self.rows = plan_rows + 2  # with PlanMessage.packed's header
        self.row_of = np.full(max(agents, me + 1), -1, dtype=np.int64)
        self.row_of[me] = kernel.OWN
        self._allocate(1 + min(max(agents - 1, 1), ROWS_STEP))

    def _allocate(self, count: int) -> None:
        """Room for ``count`` rows (the own plans' and one per sender), the plans held kept."""
        old = getattr(self, "held", None)
        plans = np.zeros((count, DEPTH, self.rows, 3))
        steps = np.full((count, DEPTH), kernel.EMPTY, dtype=np.int64)
        acks = np.full((count, DEPTH), -1, dtype=np.int64)
        info = np.full((count, 2), kernel.EMPTY, dtype=np.int64)
        info[:, kernel.SENDER] = -1
        info[kernel.OWN, kernel.SENDER] = self.me
        if old is not None:
            n = old[0].shape[0]
            plans[:n], steps[:n], acks[:n], info[:n] = old[:4]
        self.held = (plans, steps, acks, info, self.row_of)

    @property
    def newest_own(self) -> int:
        """The step of the newest own plan kept."""
        return int(self.held[3][kernel.OWN, kernel.NEWEST])

    def grow(self, inbox: dict[int, PlanMessage]) -> None:
        """Rows for the inbox's senders that have none (in steps of ``ROWS_STEP``), and room for
        their indices."""
        top = max(inbox) + 1
        if top > self.row_of.shape[0]:
            self.row_of = np.concatenate((self.row_of, np.full(top - self.row_of.shape[0], -1, dtype=np.int64)))
        missing = sum(1 for j in inbox if self.row_of[j] < 0)
        count = self.held[0].shape[0] - 1 + max(missing, 1)
        self._allocate(1 + -(-count // ROWS_STEP) * ROWS_STEP)

    def remember(self, message: PlanMessage) -> None:
        """An own broadcast (kept unless it is of another length than the window's plans)."""
        kernel.remember(message.packed, self.held)

    def inbox_arrays(self, inbox: dict[int, PlanMessage]) -> tuple[np.ndarray, np.ndarray]:
        """The inbox's plans stacked as ``PlanMessage.packed`` (read-only) and what each acknowledges
        of this agent's plans (-1: not known)."""
        msgs = inbox.values()
        if len(inbox) == 1:
            (msg,) = msgs
            packed = msg.packed
        else:
            packed = np.concatenate([msg.packed for msg in msgs])
            packed.setflags(write=False)
        me = self.me
        acks = np.array([-1 if msg.heard is None else msg.heard.get(me, -1) for msg in msgs], dtype=np.int64)
        return packed, acks

    def pairs(self, inbox: dict[int, PlanMessage]) -> tuple[np.ndarray, np.ndarray]:
        """The received plans and the own plans of their steps that the separating planes pair
        (:func:`~swarmpc.kernels.window.window_pairs`, which holds the inbox's plans first)."""
        packed, acks = self.inbox_arrays(inbox)
        while True:
            ok, others, mine = kernel.window_pairs(packed, acks, self.held, MAX_PLAN_AGE, self.keep)
            if ok:
                return others, mine
            self.grow(inbox)

    def hold(self, inbox: dict[int, PlanMessage], oldest: int) -> None:
        """Keep the inbox's plans, those made before step ``oldest`` free to be forgotten."""
        packed, acks = self.inbox_arrays(inbox)
        while not kernel.hold(packed, acks, self.held, oldest):
            self.grow(inbox)

    def held_steps(self, sender: int) -> list[int]:
        """The steps of the plans held from ``sender``, oldest first."""
        r = self.row_of[sender] if sender < self.row_of.shape[0] else -1
        if r < 0:
            return []
        steps = self.held[1][r]
        return sorted(int(s) for s in steps if s != kernel.EMPTY)

    def heard(self) -> dict[int, int]:
        """{neighbour: step of its newest plan held}: what an own message acknowledges
        (``PlanMessage.heard``)."""
        if not self.keep:
            return {}
        heard = dict(self.held[3].tolist())  # each row's (sender, newest step); free rows: sender -1
        heard.pop(-1, None)
        heard.pop(self.me, None)  # (the own row)
        return heard


def pairs_used(others: np.ndarray, used: np.ndarray, n_inbox: int) -> dict[int, int]:
    """{neighbour: step s of the newest plan pair whose planes were used}, from the plans
    stacked by :meth:`PlanWindow.pairs` (the inbox's first) and which of them the planes used; a
    :class:`~.messages.PairsUsed` with the older pairs used when older plans were stacked."""
    out = np.empty(3 * n_inbox, dtype=np.int64)
    older = kernel.pairs_used(others, used, out)
    return covered(out, older)


def covered(out: np.ndarray, older: bool) -> dict[int, int]:
    """:func:`pairs_used`' answer from :func:`~swarmpc.kernels.window.pairs_used`' ``out``."""
    flat = out.tolist()
    senders, steps, masks = flat[0::3], flat[1::3], flat[2::3]
    if 0 in masks:  # some sender's plans were not used
        kept = [i for i, mask in enumerate(masks) if mask]
        senders, steps, masks = [senders[i] for i in kept], [steps[i] for i in kept], [masks[i] for i in kept]
    if not older:
        return dict(zip(senders, steps))
    result = PairsUsed(zip(senders, steps))
    result.window = dict(zip(senders, masks))
    return result


class PlanHistory(dict):
    """An agent's own recent broadcasts, {step: PlanMessage}, and its plan window (``window``):
    the own plans are kept for ``MAX_PLAN_AGE`` + 2 steps. :meth:`heard` is the acknowledgement
    an own message carries (``PlanMessage.heard``): the newest plan of each neighbour held."""

    def __init__(self, window: PlanWindow) -> None:
        super().__init__()
        self.window = window

    @classmethod
    def of(cls, own: dict[int, PlanMessage]) -> "PlanHistory":
        """A history of the own plans ``own`` whose window holds nothing received (the inbox's
        plan pairs only)."""
        first = next(iter(own.values()))
        history = cls(PlanWindow(first.sender, first.sender + 1, first.positions.shape[0], keep=False))
        for msg in own.values():
            history.remember(msg)
        return history

    def remember(self, message: PlanMessage) -> None:
        """Keep an own broadcast (and forget the one ``MAX_PLAN_AGE`` + 2 steps older)."""
        self[message.step] = message
        self.pop(message.step - MAX_PLAN_AGE - 2, None)
        self.window.remember(message)

    def heard(self) -> dict[int, int]:
        """{neighbour: step of its newest plan held}."""
        return self.window.heard()
