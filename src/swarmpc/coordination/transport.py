"""How plan messages travel between agents.

Agents talk only through a :class:`Transport`: ``publish`` at the end of their step,
``receive`` at the start of the next. The in-process implementation delivers everything
published during step k at step k+1, which is the paper's "previous time-step" exchange.
:class:`LinkModelTransport` adds range, delay and loss (``[communication]``); a networked
transport implements the same three calls.

Clock: a transport counts its ``end_step`` calls. Messages published between the r-th and
the (r+1)-th call belong to publish round r (the simulator's handshake is round 0, control step
k is round k+1); with a delay of d steps they become readable after end_step call r+1+d, i.e. a
plan published at control step k is received at control step k+1+d.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from ..scenario.schema import CommunicationConfig
from .messages import PlanMessage


class Transport(Protocol):
    def publish(self, message: PlanMessage) -> None:
        """Send this agent's plan to the others."""

    def receive(self, agent: int) -> dict[int, PlanMessage]:
        """The newest plan received by ``agent`` from each other agent (by sender)."""

    def end_step(self) -> None:
        """Called once per control step after every agent has published."""


class LinkModelTransport:
    """All agents in one process, over imperfect links.

    A message published at step k by agent j reaches agent i != j at step k+1+delay_steps (plus,
    with ``delay_jitter_steps`` J > 0, an extra delay drawn uniformly from 0..J per message and
    receiver, each link delivering in step order), unless it is lost or i was farther than
    ``range`` from j when it was sent. Losses are independent per (message, receiver) with
    probability ``loss`` when ``burst_length`` is 1; with ``burst_length`` b > 1 each link
    (j, i) is a Gilbert-Elliott chain: after a loss the next message is lost too with
    probability 1 - 1/b (bursts of b messages on average), after a delivery with probability
    q = loss / (b (1 - loss)), so that a fraction ``loss`` of the messages is lost in the long run. Distances use what the messages say, never
    the agents' internals: the sender's ``positions[0]`` against the receiver's latest published
    ``positions[0]`` at the end of the publish round (its message of the same round if it sent
    one, else an older one; a receiver that has never published is taken to be in range). So in
    a round where both publish, range is symmetric.

    ``receive(i)`` returns, per sender, the newest message (by ``step``) that has reached i;
    older ones stay until replaced, so a silent or out-of-range neighbour's last plan remains.

    Loss draws come from ``numpy.random.default_rng((seed, round, sender))``: one uniform number
    per receiver, independent of publish order, range and delay, so a seed gives the same
    losses whatever else changes; the extra delays from ``default_rng((seed, round, sender, 1))``.

    Args:
        n_agents: N.
        config: the ``[communication]`` table; None means ideal links (range infinite, no delay,
            no loss), which is :class:`InProcessTransport`.
    """

    def __init__(self, n_agents: int, config: CommunicationConfig | None = None) -> None:
        self.n_agents = n_agents
        self.config = config
        self.range = math.inf if config is None else float(config.range)
        self.delay_steps = 0 if config is None else int(config.delay_steps)
        self.loss = 0.0 if config is None else float(config.loss)
        self.seed = 0 if config is None else int(config.seed)
        self.burst_length = 1.0 if config is None else float(config.burst_length)
        self.jitter = 0 if config is None else int(config.delay_jitter_steps)
        self.round = 0  # publish round: number of end_step calls so far
        self._pending: list[PlanMessage] = []
        self._in_flight: dict[int, list[tuple[PlanMessage, list[int]]]] = {}  # due round -> [(msg, receivers)]
        bursty = self.burst_length > 1.0 and self.loss > 0.0
        self._bad = np.zeros((n_agents, n_agents), dtype=bool) if bursty else None  # links in a loss burst
        self._stay_bad = 1.0 - 1.0 / self.burst_length  # P(lost | the link's last message was lost)
        self._go_bad = self.loss / (self.burst_length * (1.0 - self.loss)) if bursty else self.loss
        self._last_due = np.zeros((n_agents, n_agents), dtype=np.int64) if self.jitter else None
        self._inbox: list[dict[int, PlanMessage]] = [{} for _ in range(n_agents)]
        self._last_position: list[np.ndarray | None] = [None] * n_agents  # (kept only with a finite range)
        self._ranged = math.isfinite(self.range)  # links limited by range (else every message reaches all)
        self._everyone = [[i for i in range(n_agents) if i != j] for j in range(n_agents)]  # ideal links
        self._newest = -math.inf  # the newest step of any delivered message (every inbox holds older or equal)
        self.sent = 0  # (message, receiver) pairs attempted
        self.dropped_range = 0
        self.dropped_loss = 0

    def publish(self, message: PlanMessage) -> None:
        self._pending.append(message)

    def receive(self, agent: int) -> dict[int, PlanMessage]:
        return self._inbox[agent]

    def end_step(self) -> None:
        pending, self._pending = self._pending, []
        if self._ranged:
            for msg in pending:  # positions at the end of this publish round
                self._last_position[msg.sender] = np.asarray(msg.positions[0], dtype=float)
        for due, batch in self._scheduled(self._deliveries(pending)):
            self._in_flight.setdefault(due, []).extend(batch)
        inboxes = self._inbox
        for due in sorted(d for d in self._in_flight if d <= self.round):
            batch = self._in_flight.pop(due)
            if not batch:
                continue
            steps = [msg.step for msg, _ in batch]
            if min(steps) >= self._newest:  # nothing delivered so far is newer: no comparisons needed
                for msg, receivers in batch:
                    sender = msg.sender
                    for i in receivers:
                        inboxes[i][sender] = msg
            else:
                for msg, receivers in batch:
                    sender, step = msg.sender, msg.step
                    for i in receivers:
                        box = inboxes[i]
                        old = box.get(sender)
                        if old is None or step >= old.step:
                            box[sender] = msg
            self._newest = max(self._newest, max(steps))
        self.round += 1

    @property
    def max_delay_steps(self) -> int:
        """The most control steps a plan can arrive late (older plans can no longer arrive)."""
        return self.delay_steps + self.jitter

    def _lost(self, sender: int) -> np.ndarray:
        """Which receivers (n,) lose ``sender``'s message of this round (the sender's own entry is
        drawn but not used); advances the links' loss chains."""
        draws = np.random.default_rng((self.seed, self.round, sender)).random(self.n_agents)
        if self._bad is None:
            return draws < self.loss
        bad = self._bad[sender]
        lost = np.where(bad, draws < self._stay_bad, draws < self._go_bad)
        bad[:] = lost
        return lost

    def _scheduled(self, deliveries: list[tuple[PlanMessage, list[int]]]):
        """(due round, [(msg, receivers)]) of this round's deliveries: all due after delay_steps
        rounds, or each receiver after its own extra delay, in step order per link."""
        base = self.round + self.delay_steps
        if not self.jitter:
            return [(base, deliveries)]
        out: dict[int, list] = {}
        last = self._last_due
        for msg, receivers in deliveries:
            if not receivers:
                continue
            j = msg.sender
            extra = np.random.default_rng((self.seed, self.round, j, 1)).integers(0, self.jitter + 1, self.n_agents)
            by_due: dict[int, list[int]] = {}
            for i in receivers:
                due = max(base + int(extra[i]), int(last[j, i]))  # never before the link's previous message
                last[j, i] = due
                by_due.setdefault(due, []).append(i)
            for due, who in by_due.items():
                out.setdefault(due, []).append((msg, who))
        return sorted(out.items())

    def _deliveries(self, pending: list[PlanMessage]) -> list[tuple[PlanMessage, list[int]]]:
        """Each pending message with the agents that will get it (ascending): all others, minus
        those lost, minus those out of range, decided for all messages of the round at once (one
        distance matrix) with the same outcome as :meth:`_receivers` message by message."""
        n = self.n_agents
        if not pending:
            return []
        if n < _VECTOR_FROM:
            return [(msg, self._receivers(msg)) for msg in pending]
        count = len(pending)
        senders = np.fromiter((msg.sender for msg in pending), dtype=np.intp, count=count)
        keep = np.ones((count, n), dtype=bool)
        keep[np.arange(count), senders] = False
        self.sent += count * (n - 1)
        if self.loss > 0.0:
            lost = keep & np.array([self._lost(j) for j in senders.tolist()])
            self.dropped_loss += int(lost.sum())
            keep &= ~lost
        if self._ranged:
            here = np.array([msg.positions[0] for msg in pending], dtype=float)  # (M, 3)
            known = np.array([p is not None for p in self._last_position])
            there = np.array([np.zeros(3) if p is None else p for p in self._last_position])  # (N, 3)
            d = [here[:, k, None] - there[None, :, k] for k in range(3)]  # per coordinate: no einsum over 3
            dist = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            reach = (dist <= self.range) | ~known
            # within rounding of the range (far wider than the ulps the sum's order may change), decide
            # exactly as _in_range does (np.linalg.norm): elsewhere the decision cannot differ
            edge = keep & known & (np.abs(dist - self.range) <= 1e-9 * max(1.0, self.range))
            if edge.any():
                for a, i in zip(*np.nonzero(edge)):
                    reach[a, i] = float(np.linalg.norm(here[a] - there[i])) <= self.range
            out = keep & ~reach
            self.dropped_range += int(out.sum())
            keep &= reach
        receivers = np.nonzero(keep)[1].tolist()  # row-major: per message, receivers ascending
        ends = np.cumsum(np.count_nonzero(keep, axis=1)).tolist()
        return [(msg, receivers[a:b]) for msg, a, b in zip(pending, [0] + ends[:-1], ends)]

    def _receivers(self, msg: PlanMessage) -> list[int]:
        """Agents that will get ``msg``: all others, minus those out of range or lost."""
        j = msg.sender
        others = self._everyone[j]  # (not modified: filtered into new lists)
        self.sent += len(others)
        if self.loss > 0.0:
            lost = self._lost(j)
            kept = [i for i in others if not lost[i]]
            self.dropped_loss += len(others) - len(kept)
            others = kept
        if self._ranged:
            here = np.asarray(msg.positions[0], dtype=float)
            kept = [i for i in others if self._in_range(here, i)]
            self.dropped_range += len(others) - len(kept)
            others = kept
        return others

    def _in_range(self, here: np.ndarray, receiver: int) -> bool:
        there = self._last_position[receiver]
        return there is None or float(np.linalg.norm(here - there)) <= self.range


#: agents above which one round's range checks are one distance matrix (below, a norm per pair
#: costs less than building the matrix)
_VECTOR_FROM = 4


class InProcessTransport(LinkModelTransport):
    """All agents in one process over ideal links; messages published at step k are readable
    from step k+1 (a :class:`LinkModelTransport` with no delay, no loss, infinite range)."""

    def __init__(self, n_agents: int) -> None:
        super().__init__(n_agents, None)
