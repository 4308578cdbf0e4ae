"""The plan window: separation under one-way message loss, the record of the plan pairs used and
the audit's condition (A) ("a common plan pair"), evaluated and filed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarmpc import Simulation
from swarmpc.coordination.avoidance import MAX_PLAN_AGE, PairsUsed, covered_by, stacked_plans
from swarmpc.coordination.messages import PlanHistory, PlanMessage
from swarmpc.coordination.transport import LinkModelTransport
from swarmpc.guarantee import LOOKAHEAD, audit, common_pairs
from swarmpc.kernels.planes import NO_CROSSING, separating_rows
from swarmpc.metrics import pair_distances
from swarmpc.result import PlanPairs
from swarmpc.scenario import loads_scenario
from test_guarantee import HEAD_ON as GUARANTEE_HEAD_ON

#: the head-on pair of test_guarantee, 3 s, agent 1 a little off the line, half the messages lost
HEAD_ON = (GUARANTEE_HEAD_ON.replace("duration = 4.0", "duration = 3.0")
           .replace("start = [2.0, 0.0, -1.0]", "start = [2.0, 0.02, -1.0]") + "[communication]\nloss = 0.5\n")

#: agent 0's messages to agent 1 are lost at these publish rounds modulo PERIOD (none the other way)
PERIOD, LOST = 3, (0, 1)


class OneWayLoss(LinkModelTransport):
    """Links that lose agent 0's messages to agent 1 in rounds r with r % PERIOD in LOST, and no other."""

    def _lost(self, sender: int) -> np.ndarray:
        out = np.zeros(self.n_agents, dtype=bool)
        out[1] = sender == 0 and self.round % PERIOD in LOST
        return out


class NewestPairOnly(dict):
    """An own history that holds no received plans (no ``hold``): each neighbour's newest plan
    pair only, and no acknowledgements."""

    def heard(self) -> dict[int, int]:
        return {}


def _fly(window: bool):
    sc = loads_scenario(HEAD_ON)
    sim = Simulation(sc, transport=OneWayLoss(2, sc.communication))
    if not window:
        for agent in sim.agents:
            agent.history = NewestPairOnly(agent.history)
    return sim.run()


@pytest.fixture(scope="module")
def flights():
    return {window: _fly(window) for window in (False, True)}


def test_one_way_loss_breaks_the_newest_pair_and_not_the_window(flights):
    radius = flights[True].scenario.vehicle.radius
    newest, windowed = (flights[w].metrics["guarantee"] for w in (False, True))
    close = newest["planes_checked"]
    assert close > 30  # the pair presses on each other from about 1.9 s on
    # newest pair only: agent 1 pairs an older plan than agent 0 in two of every three steps
    assert newest["plan_mismatch_steps"] > close / 3
    # the window: a common plan pair at every close step, every near row met, 2 r_ag kept
    assert windowed["plan_mismatch_steps"] == 0 and windowed["near_infeasible_steps"] == 0
    assert windowed["unmet_plane_rows"] == 0
    assert pair_distances(flights[True].positions)[:, 0, 1].min() >= 2 * radius


def _held_by_1(k: int) -> list[int]:
    """The steps of agent 0's plans agent 1 holds at step k (no delay: step s arrives at s + 1,
    sent in publish round s + 1, the handshake's in round 0)."""
    return [s for s in range(k - 1 - MAX_PLAN_AGE, k) if (s + 1) % PERIOD not in LOST]


def test_the_window_records_the_pairs_both_hold(flights):
    res = flights[True]
    ps, win = res.plan_steps, res.plan_windows
    ks = np.arange(10, ps.shape[0])
    for k in ks:
        # agent 0 hears every message: its newest pair is k-1, and it keeps the older ones down to
        # the newest pair agent 1 acknowledged (its plan of k-1 says which of agent 0's it held)
        acked = max(_held_by_1(k - 1))
        assert ps[k, 0, 1] == k - 1 and win[k, 0, 1] == 2 ** (k - acked) - 1
        # agent 1 pairs only the plans it got
        assert ps[k, 1, 0] == max(_held_by_1(k))
        used = [ps[k, 1, 0] - d for d in range(16) if win[k, 1, 0] >> d & 1]
        assert set(used) <= set(_held_by_1(k))
    common = common_pairs(ks, np.zeros_like(ks), np.ones_like(ks), ps, win)
    assert (common == ps[ks, 1, 0]).all()  # the newest common pair is agent 1's newest


def _squeeze(result, step, agent):
    pos = result.states.copy()
    pos[step, agent, :3] = pos[step, 0, :3] + np.array([0.1, 0.0, 0.0])
    return dataclasses.replace(result, states=pos)


def test_a_violation_with_a_common_pair_is_filed_under_tracking(flights):
    res = flights[True]
    t = 80
    assert common_pairs(np.array([t - LOOKAHEAD]), np.array([0]), np.array([1]), res.plan_steps,
                        res.plan_windows)[0] >= 0
    sep = audit(_squeeze(res, t, 1))["separation_violations"]
    assert sep["total"] == 1 and sep["tracking"] == 1 and sep["plans"] == 0


def test_a_violation_without_a_common_pair_is_filed_under_plans(flights):
    res = flights[True]
    t = 80
    k = t - LOOKAHEAD
    ps, win = res.plan_steps.copy(), res.plan_windows.copy()
    # agent 1 used only a pair agent 0 did not use: none in common
    ps[k, 1, 0] = ps[k, 0, 1] - MAX_PLAN_AGE - 2
    win[k, 1, 0] = 1
    broken = dataclasses.replace(_squeeze(res, t, 1), plan_pairs=PlanPairs.from_dense(ps, win))
    assert common_pairs(np.array([k]), np.array([0]), np.array([1]), broken.plan_steps, broken.plan_windows)[0] == -1
    sep = audit(broken)["separation_violations"]
    assert sep["total"] == 1 and sep["plans"] == 1


def _message(sender, step, x, heard=None):
    positions = np.tile([x, 0.0, -1.0], (41, 1))
    return PlanMessage(sender, step, 0.02 * step, positions, np.zeros(3), 0.3, heard=heard)


def test_stacked_plans_pair_every_plan_held_and_covered_by_says_which():
    history = PlanHistory()
    for s in range(0, 10):
        history[s] = _message(0, s, 0.0)
    for s in (5, 7, 8):  # what agent 0's inbox showed at earlier steps
        history.hold({1: _message(1, s, 2.0)}, 0)
    inbox = {1: _message(1, 9, 2.0)}
    msgs, others, mine, me, made = stacked_plans(inbox, history)
    assert [m.step for m in msgs] == [9, 8, 7, 5] and made == {1: 9} and me == 0
    eps = np.full(39, 0.01)
    step = 5 + MAX_PLAN_AGE + 2  # s = 5 is older than MAX_PLAN_AGE, the others not
    used, count, normal, offset, _ = separating_rows(others, mine, 0, step, 40, 1, MAX_PLAN_AGE, eps, 0.02,
                                                    NO_CROSSING)
    assert count == 3 and list(used) == [True, True, True, False]
    # each pair's plane at every row: the own plan (x = 0) keeps its side of x = 1 by r + eps
    assert np.allclose(normal, [-1.0, 0.0, 0.0]) and np.allclose(offset, -1.0 + 0.3 + 0.01)
    covered = covered_by(msgs, made, used, count)
    assert isinstance(covered, PairsUsed) and covered == {1: 9} and covered.window == {1: 0b111}
    # a plain dict keeps nothing: the inbox's plan only
    msgs, *_ = stacked_plans(inbox, dict(history))
    assert [m.step for m in msgs] == [9]
    # the neighbour's plan of 8 says it held the own plan of 7: pairs older than 7 are not needed
    history.hold({1: _message(1, 8, 2.0, heard={0: 7})}, 0)
    msgs, *_ = stacked_plans(inbox, history)
    assert [m.step for m in msgs] == [9, 8, 7]


def test_plan_history_forgets_plans_older_than_asked_and_acknowledges():
    history = PlanHistory()
    for s in range(6):
        history.hold({2: _message(2, s, 1.0)}, s - 2)
    assert sorted(history.received[2]) == [3, 4, 5]
    assert history.heard() == {2: 5}  # what an own message made now acknowledges
    history.hold({2: _message(2, 7, 1.0)}, 0)
    history.hold({2: _message(2, 6, 1.0)}, 0)  # a late plan: held in step order
    assert list(history.received[2]) == [3, 4, 5, 6, 7] and history.heard() == {2: 7}


def test_plan_pair_windows_round_trip():
    pairs = PlanPairs(2, 2)
    used = PairsUsed({1: 4})
    used.window[1] = 0b101
    pairs.add(0, [used, {0: 3}])
    pairs.add(1, [{}, {0: 4}])
    again = PlanPairs.from_arrays(_Extras(pairs.arrays()))
    assert np.array_equal(again.dense_windows(), pairs.dense_windows())
    assert pairs.dense_windows()[0, 0, 1] == 0b101 and pairs.dense_windows()[0, 1, 0] == 1
    assert pairs.dense_windows()[1, 0, 1] == 0


class _Extras(dict):
    @property
    def files(self):
        return list(self)
