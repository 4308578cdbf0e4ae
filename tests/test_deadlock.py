"""Deadlock resolution (``[deadlock]``, docs/safety.md "Deadlock resolution").

The constructed deadlock: two agents at rest on their goals 1.4 m apart (less than the far rows'
pair distance of 2 x 0.745 m plus the third agent's width) and a third at rest behind them whose
goal lies beyond the gap. Without the resolution it presses on both planes and stays; with it, the
two make room and it passes between them; with the yield turned off, it goes round on the right.
Every step keeps 2 r_ag. Distances are recomputed with NumPy.
"""

from __future__ import annotations

import numpy as np
import pytest

import swarmpc
from swarmpc.control.deadlock import DeadlockResolver, detour
from swarmpc.scenario import ScenarioError, loads_scenario, parse_scenario
from swarmpc.scenario.deadlock import DeadlockConfig

from independent import closest_pair_per_step

GAP = 1.4  # m between the two agents at rest (the 30-agent campaign's stuck pockets: 1.4-1.5 m)
GOAL = np.array([1.5, 0.0])  # m, the third agent's goal, beyond the gap (it starts at (-0.6, 0))


def pocket(enabled: bool, duration: float = 12.0, **table):
    agents = [{"start": [0.0, -GAP / 2, -2.0], "offset": [0.0, -GAP / 2, 0.0]},
              {"start": [0.0, GAP / 2, -2.0], "offset": [0.0, GAP / 2, 0.0]},
              {"start": [-0.6, 0.0, -2.0], "offset": [GOAL[0], GOAL[1], 0.0]}]
    data = {"name": "pocket", "duration": duration,
            "reference": {"type": "hover", "position": [0.0, 0.0, -2.0]}, "agents": agents,
            "simulation": {"integrator": "rk4"}, "avoidance": {"crossing_rule": True},
            "deadlock": {"enabled": enabled, **table}}
    sc = parse_scenario(data, "pocket")
    sim = swarmpc.Simulation(sc)
    return sc, sim.run(), [a.deadlock for a in sim.agents]


@pytest.fixture(scope="module")
def pocket_runs():
    runs = {on: pocket(on) for on in (False, True)}
    runs["no yield"] = pocket(True, yield_range=0.1)  # nobody at its goal makes room: a detour
    return runs


def test_without_the_resolution_the_agent_stays_in_the_pocket(pocket_runs):
    sc, res, _ = pocket_runs[False]
    final = np.linalg.norm(res.positions[-1, 2, :2] - GOAL)
    assert final > 1.5, final  # pressed on both planes, short of the gap
    assert closest_pair_per_step(res.positions).min() >= 2.0 * sc.vehicle.radius


def _arrives_safely(sc, res):
    sep = closest_pair_per_step(res.positions)
    assert sep.min() >= 2.0 * sc.vehicle.radius, (sep.min(), int(np.argmin(sep)))
    err = np.linalg.norm(res.positions[:, :, :2] - res.reference[:, :, :2], axis=-1)
    assert err[-1].max() < 0.3, err[-1]
    # the others end on their goals (pushed or made room, not displaced), and the rows are the same: all met
    assert err[-1, :2].max() < 0.05
    assert res.metrics["guarantee"]["near_infeasible_steps"] == 0


def test_with_the_resolution_the_two_make_room_and_it_passes_between_them(pocket_runs):
    sc, res, resolvers = pocket_runs[True]
    _arrives_safely(sc, res)
    first, second, third = resolvers
    assert first.yields >= 1 and second.yields >= 1  # both at their goals, both made room
    assert third.detours == 0  # the yield came first, no detour was needed
    passing = np.abs(res.positions[:, 2, 0]) < 0.3  # while it crosses the line of the two
    assert passing.any() and np.abs(res.positions[passing, 2, 1]).max() < 0.3  # through the gap


def test_without_the_yield_it_goes_round_on_the_right_and_arrives(pocket_runs):
    sc, res, resolvers = pocket_runs["no yield"]
    _arrives_safely(sc, res)
    assert resolvers[2].detours >= 1 and resolvers[0].yields == 0
    assert res.positions[:, 2, 1].max() > GAP / 2 + 0.5  # round the agent on its right (east, +y)
    assert res.positions[:, 2, 1].min() > -0.2  # never round the left one


def test_the_recorded_reference_stays_the_goal(pocket_runs):
    """The detour changes what the MPCs track, not the agent's reference (nor the metrics' goal)."""
    _, res, _ = pocket_runs[True]
    assert np.allclose(res.reference[:, 2, :2], GOAL)


def _clear_of(way, start, centres, clearance):
    """The smallest distance from the polyline start -> way to the centres not holding the start."""
    points = np.vstack([start] + list(way))
    outside = np.linalg.norm(centres - start, axis=1) >= clearance
    t = np.linspace(0.0, 1.0, 401)[:, None]
    dense = np.vstack([a + t * (b - a) for a, b in zip(points[:-1], points[1:])])
    return np.linalg.norm(dense[:, None] - centres[outside][None], axis=2).min()


def test_detour_goes_round_the_discs_and_prefers_the_right():
    centres = np.array([[0.0, -GAP / 2], [0.0, GAP / 2]])
    start = np.array([-0.6, 0.0])
    way = detour(start, GOAL, centres, 0.85)
    assert way is not None and np.allclose(way[-1], GOAL) and len(way) > 1
    assert way[0][1] > 0.0  # the first waypoint on the right (east of the line to the goal)
    assert _clear_of(way, start, centres, 0.85) >= 0.85 - 1e-6
    # the pocket is symmetric: both ways are equally long, the right-hand rule picks the side


def test_detour_is_straight_without_neighbours_and_none_when_the_goal_is_walled_in():
    assert np.allclose(detour(np.zeros(2), GOAL, np.zeros((0, 2)), 0.85)[0], GOAL)
    ring = GOAL + 1.0 * np.column_stack((np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)))
    assert detour(np.array([-3.0, 0.0]), GOAL, ring, 0.85) is None


def _hover(goal, horizon=40):
    ref_p = np.tile([goal[0], goal[1], -2.0], (horizon, 1))
    return ref_p, np.zeros_like(ref_p)


def test_resolver_detours_only_when_stuck_beside_a_neighbour():
    cfg = DeadlockConfig(enabled=True)
    ref_p, ref_v = _hover(GOAL)
    here, still = np.array([-0.6, 0.0, -2.0]), np.zeros(3)
    neighbours = np.array([[0.0, -GAP / 2], [0.0, GAP / 2]])
    alone, beside = DeadlockResolver(cfg), DeadlockResolver(cfg)
    for k in range(200):  # 4 s at rest, 2.1 m short
        t = 0.02 * k
        p_alone, _ = alone.reference(t, here, still, ref_p, ref_v, np.zeros((0, 2)))
        p_beside, v_beside = beside.reference(t, here, still, ref_p, ref_v, neighbours)
        if t < cfg.detour_patience:
            assert p_beside is ref_p  # not stuck yet: the neighbours may still make room
    assert p_alone is ref_p and alone.detours == 0  # no neighbour: nothing to resolve
    assert beside.detours == 1 and p_beside[0, 1] > 0.0 and np.all(v_beside[:, :2] == 0.0)
    # a hover at the carrot, on the detour about lookahead along it, not at its first corner
    way = np.array(beside.path)
    carrot = p_beside[0, :2]
    on_way = min(np.linalg.norm(carrot - a) + np.linalg.norm(b - carrot) - np.linalg.norm(b - a)
                 for a, b in zip(way[:-1], way[1:]))
    assert on_way < 1e-9 and abs(np.linalg.norm(carrot - here[:2]) - cfg.lookahead) < 0.1
    assert np.linalg.norm(way - carrot, axis=1).min() > 0.05  # between the corners, not at one
    assert np.all(p_beside[:, 2] == ref_p[:, 2])  # the altitude reference is untouched
    at_goal = DeadlockResolver(cfg)
    for k in range(100):  # within the tolerance of its goal: never stuck
        out, _ = at_goal.reference(0.02 * k, np.array([1.4, 0.0, -2.0]), still, ref_p, ref_v, 2.0 * neighbours + GOAL)
    assert out is ref_p and at_goal.detours == 0 and at_goal.yields == 0


def test_an_agent_at_its_goal_makes_room_for_a_resting_neighbour_pressed_on_it():
    cfg = DeadlockConfig(enabled=True)
    ref_p, ref_v = _hover(GOAL)
    here, still = np.array([GOAL[0], GOAL[1], -2.0]), np.zeros(3)
    beside = np.array([[GOAL[0] - 0.74, GOAL[1]]])  # closer than any two goals: stuck there
    moving, resting = DeadlockResolver(cfg), DeadlockResolver(cfg)
    for k in range(100):
        t = 0.02 * k
        moving.reference(t, here, still, ref_p, ref_v, beside, np.array([False]))
        out, _ = resting.reference(t, here, still, ref_p, ref_v, beside, np.array([True]))
    assert moving.yields == 0 and resting.yields == 1
    assert np.allclose(out[:, :2], GOAL + [cfg.yield_distance, 0.0])  # away from the neighbour
    later, _ = resting.reference(1.98 + cfg.yield_time + 0.02, here, still, ref_p, ref_v, np.zeros((0, 2)))
    assert later is ref_p  # and back to its goal after yield_time


def test_the_yield_point_keeps_clear_of_the_other_neighbours():
    """Straight away from the pressing neighbour sits another agent on its goal 1 m off: the
    yield turns (right first) to a point that presses on no one else, so no chain of yields."""
    cfg = DeadlockConfig(enabled=True)
    ref_p, ref_v = _hover(GOAL)
    here, still = np.array([GOAL[0], GOAL[1], -2.0]), np.zeros(3)
    beside = np.array([[GOAL[0] - 0.74, GOAL[1]], [GOAL[0] + 1.0, GOAL[1]]])
    r = DeadlockResolver(cfg)
    for k in range(60):
        out, _ = r.reference(0.02 * k, here, still, ref_p, ref_v, beside, np.array([True, True]))
    assert r.yields == 1
    point = out[0, :2]
    assert np.isclose(np.linalg.norm(point - GOAL), cfg.yield_distance)
    assert np.linalg.norm(point - beside[1]) >= cfg.clearance  # clear of the other one
    assert np.linalg.norm(point - beside[0]) > np.linalg.norm(GOAL - beside[0])  # still away from the first
    assert point[1] > GOAL[1]  # turned to the right (east) of "away" (north)


def test_the_carrot_runs_ahead_along_the_detour_and_hands_back_to_the_goal():
    cfg = DeadlockConfig(enabled=True)
    ref_p, ref_v = _hover(GOAL)
    r = DeadlockResolver(cfg)
    r.path, r._since = [np.array([-0.6, 0.0]), np.array([-0.6, 1.0]), np.array([1.5, 1.0]), GOAL], 0.0
    moving = np.array([0.5, 0.0, 0.0])  # not stuck
    out, _ = r.reference(0.02, np.array([-0.6, 0.9, -2.0]), moving, ref_p, ref_v, np.zeros((0, 2)))
    assert np.allclose(out[0, :2], [0.2, 1.0])  # 0.1 m from the corner (within reach: the next leg), 0.8 m along it
    out, _ = r.reference(0.04, np.array([1.0, 1.05, -2.0]), moving, ref_p, ref_v, np.zeros((0, 2)))
    assert np.allclose(out[0, :2], [1.5, 0.7])  # round the second corner: 0.5 m, then 0.3 m down
    out, _ = r.reference(0.06, np.array([1.5, 0.5, -2.0]), moving, ref_p, ref_v, np.zeros((0, 2)))
    assert out is ref_p and r.path == []  # the goal is nearer than the lookahead: tracked again


def test_a_detour_that_leads_far_from_the_goal_is_not_taken():
    """A wall of neighbours 12 m long across the way: going round it is ~10 m longer than the
    straight line, more than max_extra, so the agent steps to its right (and waits for room)."""
    cfg = DeadlockConfig(enabled=True)
    ref_p, ref_v = _hover(GOAL)
    wall = np.column_stack((np.zeros(17), np.linspace(-6.0, 6.0, 17)))
    here = np.array([-0.74, 0.0, -2.0])
    r = DeadlockResolver(cfg)
    for k in range(160):
        r.reference(0.02 * k, here, np.zeros(3), ref_p, ref_v, wall)
    assert r.detours == 1 and len(r.path) == 3  # where it was, one step, the goal
    step = r.path[1] - here[:2]
    assert np.isclose(np.linalg.norm(step), cfg.clearance) and step[1] > 0.0  # to its right
    assert np.linalg.norm(r.path[1] - GOAL) < np.linalg.norm(here[:2] - GOAL)  # no farther from the goal


def test_moving_agents_are_not_stuck():
    cfg = DeadlockConfig(enabled=True)
    ref_p, ref_v = _hover(GOAL)
    r = DeadlockResolver(cfg)
    for k in range(200):  # circling at 0.5 m/s beside a neighbour, never closer to the goal
        r.reference(0.02 * k, np.array([-0.6, 0.0, -2.0]), np.array([0.5, 0.0, 0.0]), ref_p, ref_v,
                    np.array([[0.0, 0.5]]))
    assert r.detours == 0


BASE = ('name = "t"\nduration = 0.1\n[reference]\ntype = "hover"\nposition = [0.0, 0.0, -2.0]\n'
        '[[agents]]\nstart = [0.0, 0.0, -2.0]\n')


@pytest.mark.parametrize("table, needle", [
    ("[deadlock]\nenable = true\n", "enable"),
    ("[deadlock]\npatience = -1.0\n", "patience"),
    ("[deadlock]\nclearance = 0.2\n", "waypoint_reach"),
    ("[deadlock]\ndetour_patience = 0.5\n", "detour_patience"),
    ("[deadlock]\nenabled = 3\n", "enabled"),
])
def test_bad_deadlock_keys_are_refused_by_name(table, needle):
    with pytest.raises(ScenarioError, match=needle):
        loads_scenario(BASE + table)


def test_the_table_is_off_by_default_and_round_trips():
    sc = loads_scenario(BASE)
    assert sc.deadlock == DeadlockConfig() and not sc.deadlock.enabled
    on = loads_scenario(BASE + "[deadlock]\nenabled = true\npatience = 2.0\n")
    assert on.deadlock.enabled and on.deadlock.patience == 2.0


@pytest.mark.parametrize("kind", ["swap", "transitions"])
def test_goal_campaigns_turn_it_on_with_the_crossing_rule_only(kind):
    from swarmpc.campaign import TrialSpec, make_scenario

    def enabled(formulation, crossing=True, k=kind):
        return make_scenario(TrialSpec(formulation, 4, 0, 0, 30.0, kind=k, crossing_rule=crossing)).deadlock.enabled

    assert enabled("safe") and not enabled("safe", crossing=False) and not enabled("paper")
    assert not enabled("safe", crossing=False, k="follow")
