"""Transports: the ideal in-process exchange and the link model (range, delay, loss)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc.coordination.messages import PlanMessage
from swarmpc.coordination.transport import InProcessTransport, LinkModelTransport, Transport
from swarmpc.scenario.schema import CommunicationConfig


def message(sender: int, step: int, position=(0.0, 0.0, 0.0)) -> PlanMessage:
    pos = np.tile(np.asarray(position, dtype=float), (5, 1))
    return PlanMessage(sender, step, 0.02 * step, pos, np.zeros(3), 0.3)


def run_rounds(transport: Transport, n: int, rounds: int, positions=None, silent=lambda j, k: False):
    """Step -1 (handshake) .. rounds-2: each agent reads, then publishes; returns what each agent
    read at each step: received[k+1][i] = {sender: step of the message}."""
    received = []
    for k in range(-1, rounds - 1):
        received.append([{s: m.step for s, m in transport.receive(i).items()} for i in range(n)])
        for j in range(n):
            if not silent(j, k):
                pos = (0.0, 0.0, 0.0) if positions is None else positions(j, k)
                transport.publish(message(j, k, pos))
        transport.end_step()
    return received


def test_both_implement_the_protocol():
    for t in (InProcessTransport(3), LinkModelTransport(3, CommunicationConfig())):
        assert isinstance(t, LinkModelTransport)
        for name in ("publish", "receive", "end_step"):
            assert callable(getattr(t, name))


def test_in_process_delivers_at_the_next_step_to_everyone_else():
    t = InProcessTransport(3)
    t.publish(message(0, 4))
    t.publish(message(2, 4))
    assert t.receive(1) == {}  # nothing before end_step
    t.end_step()
    assert set(t.receive(1)) == {0, 2} and set(t.receive(0)) == {2} and set(t.receive(2)) == {0}
    assert t.receive(1)[0].step == 4


def test_in_process_is_the_link_model_with_ideal_links():
    n, rounds = 4, 30
    silent = lambda j, k: (j == 2 and k >= 10) or (j == 3 and k % 3 == 0)  # noqa: E731
    rng = np.random.default_rng(0)
    positions = rng.uniform(-1e3, 1e3, size=(rounds + 1, n, 3))
    pos = lambda j, k: positions[k + 1, j]  # noqa: E731
    ideal = run_rounds(InProcessTransport(n), n, rounds, pos, silent)
    config = CommunicationConfig(range=1e9, delay_steps=0, loss=0.0, seed=3)
    assert run_rounds(LinkModelTransport(n, config), n, rounds, pos, silent) == ideal
    assert run_rounds(LinkModelTransport(n, None), n, rounds, pos, silent) == ideal
    for k in range(1, rounds):  # the paper's exchange: the plans of step k-1, or the newest one
        for i in range(n):
            for s, step in ideal[k][i].items():
                assert s != i
                newest = max(kk for kk in range(-1, k - 1) if not silent(s, kk))
                assert step == newest


@pytest.mark.parametrize("delay", [0, 1, 2, 5])
def test_delay_is_exact(delay):
    n, rounds = 3, 20
    received = run_rounds(LinkModelTransport(n, CommunicationConfig(delay_steps=delay)), n, rounds)
    for k in range(-1, rounds - 1):  # what is read at step k was published at step k - 1 - delay
        for i in range(n):
            expected = {s: k - 1 - delay for s in range(n) if s != i} if k - 1 - delay >= -1 else {}
            assert received[k + 1][i] == expected, (k, i)


def test_loss_rate_is_right_reproducible_and_independent_of_publish_order():
    n, rounds, loss = 10, 400, 0.2
    config = CommunicationConfig(loss=loss, seed=42)

    def arrivals(order_seed=None, cfg=config):
        t = LinkModelTransport(n, cfg)
        got = np.zeros((rounds, n, n), dtype=bool)  # [round, sender, receiver]
        rng = np.random.default_rng(order_seed)
        for r in range(rounds):
            order = rng.permutation(n) if order_seed is not None else range(n)
            for j in order:
                t.publish(message(int(j), r))
            t.end_step()
            for i in range(n):
                for s, m in t.receive(i).items():
                    got[r, s, i] |= m.step == r
        return got, t

    got, t = arrivals()
    pairs = rounds * n * (n - 1)
    lost = pairs - got.sum()
    assert t.sent == pairs and t.dropped_loss == lost and t.dropped_range == 0
    assert abs(lost / pairs - loss) < 4 * np.sqrt(loss * (1 - loss) / pairs)  # 4 sigma
    np.testing.assert_array_equal(arrivals()[0], got)  # same seed, same losses
    np.testing.assert_array_equal(arrivals(order_seed=7)[0], got)  # whatever the publish order
    other, _ = arrivals(cfg=config.model_copy(update={"seed": 43}))
    assert (other != got).any()
    # losses are independent per receiver: a message reaching one does not imply reaching another
    both = (got[:, 0, 1] & got[:, 0, 2]).mean()
    assert both == pytest.approx(got[:, 0, 1].mean() * got[:, 0, 2].mean(), abs=0.06)


def test_lost_plan_leaves_the_older_one_in_place():
    t = LinkModelTransport(2, CommunicationConfig(loss=0.5, seed=1))
    seen = []
    for r in range(200):
        t.publish(message(0, r))
        t.end_step()
        seen.append(t.receive(1).get(0).step if 0 in t.receive(1) else None)
    steps = [s for s in seen if s is not None]
    assert steps == sorted(steps)  # never goes back
    assert any(s < r for r, s in enumerate(seen) if s is not None)  # stale plans were kept


def test_range_cut_off_uses_published_positions():
    t = LinkModelTransport(3, CommunicationConfig(range=5.0))
    t.publish(message(0, 0, (0.0, 0.0, 0.0)))
    t.publish(message(1, 0, (4.9, 0.0, 0.0)))  # 4.9 m from 0: in range
    t.publish(message(2, 0, (0.0, 5.1, 0.0)))  # 5.1 m from 0, 7.07 m from 1: out of range
    t.end_step()
    assert set(t.receive(0)) == {1} and set(t.receive(1)) == {0} and set(t.receive(2)) == set()
    assert t.dropped_range == 4 and t.sent == 6
    # agent 2 comes within 4 m of 0 (still 6.4 m from 1): 0 and 2 now hear each other
    t.publish(message(0, 1, (0.0, 0.0, 0.0)))
    t.publish(message(1, 1, (4.9, 0.0, 0.0)))
    t.publish(message(2, 1, (0.0, 4.0, 0.0)))
    t.end_step()
    assert t.receive(0)[2].step == 1 and t.receive(2)[0].step == 1
    assert 2 not in t.receive(1) and 1 not in t.receive(2)


def test_range_against_a_silent_receivers_last_position():
    """A receiver that publishes nothing is where its newest message put it."""
    t = LinkModelTransport(2, CommunicationConfig(range=5.0))
    t.publish(message(0, 0, (0.0, 0.0, 0.0)))
    t.publish(message(1, 0, (4.0, 0.0, 0.0)))
    t.end_step()
    for k, x, heard in ((1, 8.0, True), (2, -2.0, False), (3, 1.0, True)):  # 1 silent at (4, 0, 0)
        t.publish(message(0, k, (x, 0.0, 0.0)))
        t.end_step()
        assert (t.receive(1)[0].step == k) is heard, k
    assert t.receive(1)[0].step == 3 and t.dropped_range == 1
    # a receiver that has never published is taken to be in range
    t = LinkModelTransport(2, CommunicationConfig(range=1.0))
    t.publish(message(0, 0, (100.0, 0.0, 0.0)))
    t.end_step()
    assert t.receive(1)[0].step == 0


def test_a_silent_sender_keeps_its_last_plan_and_nobody_hears_itself():
    n = 3
    received = run_rounds(InProcessTransport(n), n, 12, silent=lambda j, k: j == 1 and k >= 4)
    for k in range(6, 12):
        assert received[k][0][1] == 3 and received[k][2][1] == 3
        assert all(i not in received[k][i] for i in range(n))


def test_delay_loss_and_range_together_are_reproducible():
    config = CommunicationConfig(range=3.0, delay_steps=2, loss=0.3, seed=5)
    rng = np.random.default_rng(1)
    positions = rng.uniform(-3, 3, size=(41, 5, 3))
    pos = lambda j, k: positions[k + 1, j]  # noqa: E731
    a = run_rounds(LinkModelTransport(5, config), 5, 40, pos)
    b = run_rounds(LinkModelTransport(5, config), 5, 40, pos)
    assert a == b
    for k in range(len(a)):
        for i in range(5):
            assert all(step <= k - 1 - 1 - 2 for step in a[k][i].values())  # never earlier than the delay


@pytest.mark.parametrize("n", [3, 6])
def test_an_older_plan_arriving_later_does_not_replace_a_newer_one(n):
    """Inboxes keep the newest plan by step even if a transport is fed steps out of order
    (the delivery skips the comparison only when nothing delivered before is newer)."""
    t = InProcessTransport(n)
    plan = np.zeros((4, 3))
    for step, expect in ((5, 5), (3, 5), (5, 5), (7, 7)):
        t.publish(PlanMessage(0, step, 0.0, plan, np.zeros(3), 0.2))
        t.end_step()
        assert all(t.receive(i)[0].step == expect for i in range(1, n))
    t.publish(PlanMessage(1, 2, 0.0, plan, np.zeros(3), 0.2))  # another sender's first, older than 7
    t.end_step()
    assert t.receive(0)[1].step == 2 and t.receive(2)[0].step == 7
