"""The vectorised link model (one distance matrix per round) decides exactly as the per-pair
check did, and plan messages answer ``positions_at`` from a cache with the same numbers."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc.coordination.messages import PlanMessage
from swarmpc.coordination.transport import LinkModelTransport
from swarmpc.scenario.schema import CommunicationConfig


class PerPair(LinkModelTransport):
    """The link model as it was: every message's receivers decided one pair at a time."""

    def _deliveries(self, pending):
        return [(msg, self._receivers(msg)) for msg in pending]


def drive(transport, n, rounds, rng_seed, silent_p, spread):
    """Random positions (some pairs placed exactly at the range), random silence; returns what
    every agent reads every round, in the inboxes' own order."""
    rng = np.random.default_rng(rng_seed)
    seen = []
    for k in range(-1, rounds - 1):
        seen.append([[(s, m.step) for s, m in transport.receive(i).items()] for i in range(n)])
        pos = rng.uniform(-spread, spread, size=(n, 3))
        if transport.range < np.inf and n > 1:  # an exact-range pair: d == range to the last bit
            pos[1] = pos[0] + np.array([transport.range, 0.0, 0.0])
        for j in range(n):
            if rng.random() >= silent_p:
                plan = np.tile(pos[j], (4, 1))
                transport.publish(PlanMessage(j, k, 0.02 * k, plan, np.zeros(3), 0.3))
        transport.end_step()
    return seen, (transport.sent, transport.dropped_range, transport.dropped_loss)


@pytest.mark.parametrize("n", [3, 5, 12, 40])
@pytest.mark.parametrize("comm", [
    dict(range=3.0), dict(range=3.0, loss=0.3, seed=7), dict(range=1.0, delay_steps=2),
    dict(loss=0.2, delay_steps=1, seed=1), dict(),
])
def test_vectorised_link_model_matches_per_pair(n, comm):
    cfg = CommunicationConfig(**comm)
    fast = drive(LinkModelTransport(n, cfg), n, 25, 9, 0.15, 4.0)
    slow = drive(PerPair(n, cfg), n, 25, 9, 0.15, 4.0)
    assert fast == slow
    if comm.get("range") and n > 3:
        assert fast[1][1] > 0  # range drops exercised


def positions_at_reference(msg: PlanMessage, step: int, horizon: int):
    """PlanMessage._positions_at as it was before its index arrays were cached."""
    offset = step - msg.step
    idx = offset + np.arange(1, horizon + 1)
    last = msg.positions.shape[0] - 1
    covered = idx <= last
    out = msg.positions[np.minimum(idx, last)]
    if not covered.all() and last >= 2:
        pos = msg.positions
        step_v = pos[last] - pos[last - 1]
        step_a = step_v - (pos[last - 1] - pos[last - 2])
        extra = np.maximum(idx - last, 0)[:, None].astype(float)
        out = out + extra * step_v + 0.5 * extra * (extra + 1.0) * step_a
    return out, covered


def test_positions_at_cached_read_only_and_unchanged():
    rng = np.random.default_rng(2)
    plan = rng.normal(size=(41, 3))
    msg = PlanMessage(0, 10, 0.2, plan, np.zeros(3), 0.3)
    for step, horizon in ((10, 40), (11, 40), (13, 40), (10, 20), (11, 40)):
        got, covered = msg.positions_at(step, horizon)
        want, want_cov = positions_at_reference(msg, step, horizon)
        assert np.array_equal(got, want) and np.array_equal(covered, want_cov)
        assert msg.positions_at(step, horizon)[0] is got  # the cache answers the second time
        with pytest.raises(ValueError):
            got[0, 0] = 1.0  # shared among receivers: read-only


def test_positions_at_bit_identical_to_the_old_code():
    rng = np.random.default_rng(5)
    for rows in (1, 2, 3, 5, 41):
        for trial in range(30):
            msg = PlanMessage(0, 10, 0.2, rng.normal(size=(rows, 3)) * 3, np.zeros(3), 0.3)
            for step, horizon in ((10, 40), (11, 40), (16, 40), (9, 40), (12, 7), (10, 1)):
                got, covered = msg.positions_at(step, horizon)
                want, want_cov = positions_at_reference(msg, step, horizon)
                assert np.array_equal(got, want) and np.array_equal(covered, want_cov)
