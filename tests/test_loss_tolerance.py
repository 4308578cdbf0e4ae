"""The plan window: separation under one-way message loss, the record of the plan pairs used and
the audit's condition (A) ("a common plan pair"), evaluated and filed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarmpc import Simulation
from swarmpc.coordination.messages import PairsUsed, PlanMessage
from swarmpc.coordination.window import MAX_PLAN_AGE, PlanHistory, PlanWindow, pairs_used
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


def _fly(window: bool):
    sc = loads_scenario(HEAD_ON)
    sim = Simulation(sc, transport=OneWayLoss(2, sc.communication))
    for agent in sim.agents:  # without the window: each neighbour's newest plan pair only, no acknowledgements
        agent.history.window.keep = window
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


def _history(steps) -> PlanHistory:
    """Agent 0's own broadcasts of ``steps`` (at x = 0), with a window for 3 agents."""
    history = PlanHistory(PlanWindow(0, 3, 41))
    for s in steps:
        history.remember(_message(0, s, 0.0))
    return history


def test_the_window_pairs_every_plan_held_and_says_which_pairs_were_used():
    history = _history(range(0, 10))
    window = history.window
    for s in (5, 7, 8):  # what agent 0's inbox showed at earlier steps
        window.hold({1: _message(1, s, 2.0)}, 0)
    inbox = {1: _message(1, 9, 2.0)}
    others, mine = window.pairs(inbox)
    assert _steps(others) == [9, 8, 7, 5] and _steps(mine) == [9, 8, 7, 5]
    eps = np.full(39, 0.01)
    step = 5 + MAX_PLAN_AGE + 2  # s = 5 is older than MAX_PLAN_AGE, the others not
    used, count, normal, offset, _ = separating_rows(others, mine, 0, step, 40, 1, MAX_PLAN_AGE, eps, 0.02,
                                                    NO_CROSSING)
    assert count == 3 and list(used) == [True, True, True, False]
    # each pair's plane at every row: the own plan (x = 0) keeps its side of x = 1 by r + eps
    assert np.allclose(normal, [-1.0, 0.0, 0.0]) and np.allclose(offset, -1.0 + 0.3 + 0.01)
    covered = pairs_used(others, used, 1)
    assert isinstance(covered, PairsUsed) and covered == {1: 9} and covered.window == {1: 0b111}
    # without the window: the inbox's plan only
    window.keep = False
    assert _steps(window.pairs(inbox)[0]) == [9]
    window.keep = True
    # the neighbour's plan of 8 says it held the own plan of 7: pairs older than 7 are not needed
    window.hold({1: _message(1, 8, 2.0, heard={0: 7})}, 0)
    assert _steps(window.pairs(inbox)[0]) == [9, 8, 7]


def _steps(packed: np.ndarray) -> list[int]:
    """The steps of the plans stacked in ``packed`` (``PlanMessage.packed`` one after another)."""
    out, row = [], 0
    while row < packed.shape[0]:
        out.append(int(packed[row, 1]))
        row += int(packed[row, 0]) + 2
    return out


def test_the_window_holds_late_plans_and_acknowledges_the_newest():
    window = _history([]).window
    for s in range(6):
        window.hold({2: _message(2, s, 1.0)}, s - 2)
    assert window.held_steps(2) == [0, 1, 2, 3, 4, 5] and window.heard() == {2: 5}  # what an own message acknowledges
    window.hold({2: _message(2, 7, 1.0)}, 0)
    window.hold({2: _message(2, 6, 1.0)}, 0)  # a late plan: held in step order
    assert window.held_steps(2) == [0, 1, 2, 3, 4, 5, 6, 7] and window.heard() == {2: 7}


def test_the_window_makes_room_for_more_senders_and_forgets_silent_ones():
    window = PlanHistory(PlanWindow(0, 40, 41)).window
    rows = window.held[0].shape[0]
    inbox = {j: _message(j, 3, float(j)) for j in range(1, 30)}
    window.hold(inbox, 0)  # more senders than rows (one is the own plans'): the arrays grow, nothing is lost
    assert window.held[0].shape[0] > rows and all(window.held_steps(j) == [3] for j in range(1, 30))
    before = window.held[0].shape[0]
    window.hold({j: _message(j, 40, float(j)) for j in range(30, 40)}, 30)  # silent since step 3: rows reused
    assert window.held[0].shape[0] == before and all(window.held_steps(j) == [40] for j in range(30, 40))
    forgotten = [j for j in range(1, 30) if not window.held_steps(j)]
    assert len(forgotten) == 10 - (before - 1 - 29) and all(window.held_steps(j) == [3] for j in range(1, 30)
                                                         if j not in forgotten)
    assert set(window.heard()) == set(range(1, 40)) - set(forgotten)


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
