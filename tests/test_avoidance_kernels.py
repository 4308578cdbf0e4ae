"""The compiled avoidance rows, the stacked sensing and the grid reference against the NumPy code
they replaced (kept here as the reference).

The compiled rows sum the three-term dots left to right, NumPy's einsum may not (it pairs terms
for SIMD), so rows agree to rounding, not to the bit: compared at 1e-12 relative (1e-12 absolute
for entries near zero)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from solvers import through_solver

from swarmpc.coordination.avoidance import (
    MAX_PLAN_AGE,
    NO_AGENTS,
    DeviationBound,
    SensedAgent,
    SensedAgents,
    Tightening,
    sensed_agent_keepouts,
    separating_planes,
)
from swarmpc.kernels.planes import WINDOW_LAST_STEP
from swarmpc.kernels.spheres import tangent_rows
from swarmpc.coordination.constraints import KeepOuts, Kind, linearize
from swarmpc.coordination.messages import PlanMessage
from swarmpc.reference import Reference
from swarmpc.scenario import load_scenario

TIGHT = Tightening(0.02, 0.004, 5)
DEV = DeviationBound(4.0, 0.02)


def close(a, b):
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def _unit_rows_old(vectors, fallback):
    norms = np.linalg.norm(vectors, axis=1, keepdims=True)
    safe = norms[:, 0] > 1e-9
    out = fallback / np.maximum(np.linalg.norm(fallback, axis=1, keepdims=True), 1e-12)
    out[safe] = vectors[safe] / norms[safe]
    return out


def separating_planes_old(step, own_history, inbox, horizon, tight, deviation, first_step=2):
    """The NumPy reference implementation of the compiled kernel."""
    rows = slice(first_step - 1, horizon)
    mine, theirs, own_r, msg_r, signs, ages, covered = [], [], [], [], [], [], {}
    for msg in inbox.values():
        own = own_history.get(msg.step)
        age = step - 1 - msg.step
        if own is None or age > MAX_PLAN_AGE:
            continue
        mine.append(own.positions_at(step, horizon)[0][rows])
        theirs.append(msg.positions_at(step, horizon)[0][rows])
        own_r.append(own.radius)
        msg_r.append(msg.radius)
        signs.append(1.0 if own.sender < msg.sender else -1.0)
        ages.append(age)
        covered[msg.sender] = msg.step
    if not mine:
        return None, covered
    m = horizon + 1 - first_step
    steps = np.arange(first_step, horizon + 1)
    own_pos, other = np.concatenate(mine), np.concatenate(theirs)
    own_r, msg_r = np.array(own_r), np.array(msg_r)
    share = msg_r / (own_r + msg_r)
    extra = own_r  # no margin for the pair's age: both agents meet the same plane
    fb = np.zeros_like(own_pos)
    fb[:, 0] = np.repeat(signs, m)
    diff = own_pos - other
    normal = _unit_rows_old(diff, fb)
    gap = np.einsum("ij,ij->i", normal, diff)
    eps = np.tile(tight.at(steps), len(mine))
    offset = np.einsum("ij,ij->i", normal, other) + gap * np.repeat(share, m) + np.repeat(extra, m) + eps
    return (np.tile(steps, len(mine)), normal, offset), covered


def _plan(rng, hp, around=None):
    base = rng.normal(size=3) if around is None else around
    return base + np.cumsum(rng.normal(scale=0.05, size=(hp + 1, 3)), axis=0)


@pytest.mark.parametrize("seed", range(12))
def test_separating_planes_match_the_numpy_code(seed):
    rng = np.random.default_rng(seed)
    hp, me, step = int(rng.integers(3, 41)), int(rng.integers(0, 6)), 20
    history = {s: PlanMessage(me, s, s * 0.02, _plan(rng, hp), np.zeros(3), 0.15 + 0.05 * rng.random())
               for s in range(step - 1 - MAX_PLAN_AGE - 1, step) if rng.random() > 0.15}
    inbox = {}
    for j in range(int(rng.integers(0, 12))):
        if j == me:
            continue
        s = step - 1 - int(rng.integers(0, MAX_PLAN_AGE + 3)) if rng.random() < 0.4 else step - 1
        own = history.get(s)
        plan = _plan(rng, hp)
        if own is not None and rng.random() < 0.2:  # coincident rows: the fallback normal
            plan = own.positions.copy()
            plan[::2] += 0.01
        inbox[j] = PlanMessage(j, s, s * 0.02, plan, np.zeros(3), 0.15 + 0.05 * rng.random())
    planes, covered = separating_planes(step, history, inbox, hp, TIGHT, DEV)
    ref, covered_ref = separating_planes_old(step, history, inbox, hp, TIGHT, DEV)
    assert covered == covered_ref
    if ref is None:
        assert len(planes) == 0
        return
    np.testing.assert_array_equal(planes.step, ref[0])
    close(planes.normal, ref[1])
    close(planes.offset, ref[2])
    assert np.all(planes.kind == Kind.AGENT) and np.all(planes.lead == 0.0)


def test_separating_planes_fallback_normal_by_index_order():
    plan = np.zeros((5, 3))
    history = {9: PlanMessage(3, 9, 0.18, plan, np.zeros(3), 0.2)}
    inbox = {j: PlanMessage(j, 9, 0.18, plan, np.zeros(3), 0.2) for j in (1, 5)}
    planes, covered = separating_planes(10, history, inbox, 4, Tightening(0.01, 0.0, 1), DeviationBound(4.0, 0.02))
    assert covered == {1: 9, 5: 9}
    np.testing.assert_array_equal(planes.normal[:3], np.tile([-1.0, 0.0, 0.0], (3, 1)))  # 3 > 1
    np.testing.assert_array_equal(planes.normal[3:], np.tile([1.0, 0.0, 0.0], (3, 1)))  # 3 < 5
    close(planes.offset, np.full(6, 0.21))


@pytest.mark.parametrize("lengths", [(2, 2, 2), (5, 2, 7), (3, 9, 4), (6, 6, 1)])
def test_separating_planes_with_plans_of_other_lengths(lengths):
    """Plans of any length (the stacked kernel's general layout), extrapolated or held past the end."""
    rng = np.random.default_rng(sum(lengths))
    own_len, *theirs = lengths
    history = {s: PlanMessage(2, s, 0.0, rng.normal(size=(own_len, 3)), np.zeros(3), 0.2) for s in (17, 18)}
    inbox = {j: PlanMessage(j, 18 - j % 2, 0.0, rng.normal(size=(n, 3)), np.zeros(3), 0.25)
             for j, n in zip((0, 5), theirs)}
    planes, covered = separating_planes(19, history, inbox, 6, TIGHT, DEV)
    ref, covered_ref = separating_planes_old(19, history, inbox, 6, TIGHT, DEV)
    assert covered == covered_ref == {0: 18, 5: 17}
    close(planes.normal, ref[1])
    close(planes.offset, ref[2])


@pytest.mark.parametrize("seed", range(6))
def test_linearize_matches_the_numpy_code(seed):
    rng = np.random.default_rng(seed)
    hp, m = 40, int(rng.integers(1, 60))
    around = rng.normal(size=(hp, 3))
    steps = rng.integers(1, hp + 1, size=m)
    centers = rng.normal(size=(m, 3))
    centers[0] = around[steps[0] - 1]  # degenerate: (1, 0, 0)
    keep = KeepOuts(steps, centers, rng.random(m), np.full(m, Kind.OBSTACLE))
    hs = linearize(keep, around)
    normal = _unit_rows_old(around[steps - 1] - centers, np.tile([1.0, 0.0, 0.0], (m, 1)))
    close(hs.normal, normal)
    close(hs.offset, np.einsum("ij,ij->i", normal, centers) + keep.distance)
    np.testing.assert_array_equal(hs.step, steps)
    n2, o2 = tangent_rows(around[steps - 1], centers, keep.distance)
    np.testing.assert_array_equal(n2, hs.normal)
    np.testing.assert_array_equal(o2, hs.offset)


def test_sensed_agents_and_their_keepouts():
    rng = np.random.default_rng(3)
    pos, vel = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    sensed = SensedAgents(np.array([0, 2, 3, 7, 9]), pos, vel, 0.2)
    assert len(sensed) == 5 and len(NO_AGENTS) == 0
    items = list(sensed)
    assert [a.agent for a in items] == [0, 2, 3, 7, 9] and isinstance(items[0], SensedAgent)
    np.testing.assert_array_equal(items[3].position, pos[3])
    assert sensed.without({}) is sensed and len(sensed.without({0: 1, 2: 1, 3: 1, 7: 1, 9: 1})) == 0
    rest = sensed.without({2: 5, 9: 5, 4: 1})
    np.testing.assert_array_equal(rest.agents, [0, 3, 7])
    np.testing.assert_array_equal(rest.velocities, vel[[0, 2, 3]])  # rows of agents 0, 3, 7
    hp, ts, r = 8, 0.02, 0.2
    keep = sensed_agent_keepouts(rest, hp, ts, r, TIGHT, DEV)
    steps = np.arange(1, hp + 1)
    for n, other in enumerate(rest):  # the per-agent code before
        rows = slice(n * hp, (n + 1) * hp)
        np.testing.assert_array_equal(keep.center[rows], other.position + np.outer(steps * ts, other.velocity))
        np.testing.assert_array_equal(keep.distance[rows], r + other.radius + TIGHT.at(steps) + DEV.since(steps))
        np.testing.assert_array_equal(keep.step[rows], steps)
    assert np.all(keep.kind == Kind.AGENT)
    assert len(sensed_agent_keepouts(NO_AGENTS, hp, ts, r, TIGHT, DEV)) == 0


@pytest.mark.parametrize("name", ["case1", "case2", "hover", "lemniscate", "waypoints"])
def test_reference_on_grid_is_position_velocity_of_the_grid(name):
    sc = load_scenario(name)
    ref = Reference(sc.reference, offset=(0.5, -0.25, 0.125))
    for t0 in (0.0, 0.3, 7.25, 100.0):
        p, v = ref.on_grid(t0, sc.dt, 41)
        t = t0 + sc.dt * np.arange(41)
        pe, ve = ref.position_velocity(t)
        np.testing.assert_allclose(p, pe, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(v, ve, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(p[0], ref.position(t0)[0], rtol=1e-14, atol=1e-14)
        p2, _ = ref.on_grid(t0, sc.dt, 41)  # the shared evaluation, a fresh offset sum
        np.testing.assert_array_equal(p2, p)
        assert p2 is not p


def obstacle_planes_old(sensed, around, ts, radius, tight):
    """avoidance.obstacle_planes in NumPy (the reference): keep-outs, tightened, linearised."""
    horizon = around.shape[0]
    steps = np.arange(1, horizon + 1)
    centers = np.concatenate([o.center + np.outer(steps * ts, o.velocity) for o in sensed])
    dist = np.concatenate([np.full(horizon, o.radius + radius + 0.0) for o in sensed])
    steps = np.tile(steps, len(sensed))
    dist = dist + tight.at(steps)
    points = around[steps - 1]
    normal = _unit_rows_old(points - centers, np.tile([1.0, 0.0, 0.0], (len(steps), 1)))
    return steps, normal, np.einsum("ij,ij->i", normal, centers) + dist


def braking_planes_old(sensed, tail, horizon, ts, radius, tight, braking):
    """avoidance.braking_planes in NumPy (the reference)."""
    vel = (tail[2] - tail[1]) / ts
    vel[2] = 0.0
    speed = float(np.hypot(vel[0], vel[1]))
    if speed < 1e-3:
        return None
    prev = (tail[1] - tail[0]) / ts
    accel = float((vel[:2] - prev[:2]) @ vel[:2]) / (ts * speed)
    tau = braking.distance(speed, accel) / speed
    segment = tau * vel
    centers = np.array([o.center + horizon * ts * o.velocity for o in sensed])
    dist = np.array([o.radius for o in sensed]) + radius + float(tight.at(np.array([horizon]))[0])
    along = np.clip((centers - tail[2]) @ segment / float(segment @ segment), 0.0, 1.0)
    away = tail[2] + along[:, None] * segment - centers
    centred = np.hypot(away[:, 0], away[:, 1]) < 1e-6
    away[centred] = np.array([-vel[1], vel[0], 0.0]) / speed
    normal = _unit_rows_old(away, np.tile([1.0, 0.0, 0.0], (len(sensed), 1)))
    offset = np.einsum("ij,ij->i", normal, centers) + dist
    m = len(sensed)
    return np.vstack((normal, normal)), np.concatenate((offset, offset)), np.concatenate((np.full(m, tau), np.zeros(m)))


def _obstacles(rng, m):
    from swarmpc.coordination.avoidance import SensedObstacle
    return tuple(SensedObstacle(rng.normal(scale=2.0, size=3), 0.3 + rng.random(),
                                rng.normal(size=3) * (rng.random() < 0.5)) for _ in range(m))


@pytest.mark.parametrize("seed", range(8))
def test_obstacle_and_braking_planes_match_the_numpy_code(seed):
    from swarmpc.coordination.avoidance import Braking, Kind, braking_planes, obstacle_planes

    rng = np.random.default_rng(seed)
    hp, ts, r = 40, 0.02, 0.2
    sensed = _obstacles(rng, int(rng.integers(1, 4)))
    around = rng.normal(size=(hp, 3))
    around[3] = sensed[0].center + 4 * ts * sensed[0].velocity  # on a centre: the fallback normal
    hs = obstacle_planes(sensed, around, ts, r, TIGHT)
    steps, normal, offset = obstacle_planes_old(sensed, around, ts, r, TIGHT)
    np.testing.assert_array_equal(hs.step, steps)
    close(hs.normal, normal)
    close(hs.offset, offset)
    assert np.all(hs.kind == Kind.OBSTACLE) and np.all(hs.lead == 0.0)
    braking = Braking(decel=7.0, jerk=100.0, lag=0.1)
    tail = np.cumsum(rng.normal(scale=0.05, size=(3, 3)), axis=0)
    if seed == 0:  # a segment straight through the first centre's vertical
        tail[:, 1] = tail[:, 0] = np.array([-0.04, -0.02, 0.0])
        sensed = (type(sensed[0])(np.array([0.1, 0.1, 0.5]), 0.5, np.zeros(3)),) + sensed[1:]
    hs = braking_planes(sensed, tail, hp, ts, r, TIGHT, braking)
    ref = braking_planes_old(sensed, tail.copy(), hp, ts, r, TIGHT, braking)
    close(hs.normal, ref[0])
    close(hs.offset, ref[1])
    close(hs.lead, ref[2])
    np.testing.assert_array_equal(hs.step, np.full(2 * len(sensed), hp))
    assert np.all(hs.kind == Kind.BRAKING)
    still = np.zeros((3, 3))
    assert len(braking_planes(sensed, still, hp, ts, r, TIGHT, braking)) == 0
    assert braking_planes_old(sensed, still, hp, ts, r, TIGHT, braking) is None


@pytest.mark.parametrize("n", [1, 3, 7, 8, 40])
def test_sense_all_agents_is_sense_agents_per_agent(n):
    from swarmpc.bench import grid_scenario
    from swarmpc.world import World

    world = World(grid_scenario(n, 5))
    rng = np.random.default_rng(n)
    pos, vel = rng.uniform(-4, 4, size=(n, 3)), rng.normal(size=(n, 3))
    pos[-1] = pos[0] + [3.0, 0.0, 0.0]  # exactly at the range: not sensed (strict <)
    for got, i in zip(world.sense_all_agents(pos, vel, 3.0), range(n)):
        want = world.sense_agents(i, pos, vel, 3.0)
        np.testing.assert_array_equal(got.agents, want.agents)
        np.testing.assert_array_equal(got.positions, want.positions)
        np.testing.assert_array_equal(got.velocities, want.velocities)
        assert got.radius == want.radius or not len(got)
        assert not np.shares_memory(got.positions, pos) and not np.shares_memory(got.velocities, vel)


@pytest.mark.parametrize("seed", range(4))
def test_sensed_planes_are_the_linearised_sensed_keepouts(seed):
    from swarmpc.coordination.avoidance import sensed_planes

    rng = np.random.default_rng(seed)
    n, hp, ts, r = int(rng.integers(1, 6)), 40, 0.02, 0.2
    sensed = SensedAgents(np.arange(n), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), 0.25)
    around = rng.normal(size=(hp, 3))
    around[0] = sensed.positions[0] + ts * sensed.velocities[0]  # on a centre: the fallback normal
    hs = sensed_planes(sensed, around, ts, r, TIGHT, DEV)
    ref = linearize(sensed_agent_keepouts(sensed, hp, ts, r, TIGHT, DEV), around)
    np.testing.assert_array_equal(hs.step, ref.step)
    np.testing.assert_array_equal(hs.kind, ref.kind)
    close(hs.normal, ref.normal)
    close(hs.offset, ref.offset)
    np.testing.assert_array_equal(hs.normal[0], [1.0, 0.0, 0.0])
    assert len(sensed_planes(NO_AGENTS, around, ts, r, TIGHT, DEV)) == 0


@pytest.mark.parametrize("name,formulation", [("case2", "safe"), ("lossy_comms", "safe"), ("case2", "paper"),
                                              ("lossy_comms", "paper")])
def test_avoidance_row_counts_are_the_kind_counts(name, formulation):
    """AgentController.constraints counts the AGENT and OBSTACLE rows from its parts (no bincount
    of the stacked rows): the same numbers as counting the kinds. (The compiled agent step, off
    here, counts them too: tests/test_agent_step.py checks its counts against these.)"""
    from swarmpc.bench import truncated
    from swarmpc.simulation import Simulation

    sc = load_scenario(name)
    data = sc.model_dump(mode="json")
    data["avoidance"]["formulation"] = formulation
    from swarmpc.scenario import parse_scenario

    sim = Simulation(truncated(parse_scenario(data, "test"), 220), integrator="rk4")  # case2 senses from 161
    seen = {"rows": 0, "obstacle": 0, "unplanned": 0}
    for agent in sim.agents:
        through_solver(agent)  # the reference step, through constraints
        inner = agent.constraints

        def check(obs, inbox, around, inner=inner):
            rows = inner(obs, inbox, around)
            for part in (rows.keep, rows.half):
                assert part.kind.dtype.kind == "i"
            assert rows.n_agent == np.count_nonzero(rows.keep.kind == Kind.AGENT) + np.count_nonzero(
                rows.half.kind == Kind.AGENT)
            assert rows.n_obstacle == np.count_nonzero(rows.keep.kind == Kind.OBSTACLE) + np.count_nonzero(
                rows.half.kind == Kind.OBSTACLE)
            seen["rows"] += rows.n_agent
            seen["obstacle"] += rows.n_obstacle
            seen["unplanned"] += len(obs.neighbours.without(rows.plan_steps if rows.plan_steps else inbox))
            return rows

        agent.constraints = check
    sim.run()
    assert seen["rows"] > 0 and (name != "case2" or seen["obstacle"] > 0)
    assert name != "lossy_comms" or seen["unplanned"] > 0


def test_every_safe_row_says_what_it_is_about():
    """In a closed loop with obstacles, lost links and a failure (moving_obstacle, lossy_comms and
    agent_failure), every half-space row the agents pass to their x-y MPC has a source
    (HalfSpaces.source): another agent for agent rows, a scenario obstacle for obstacle rows, and
    one of an obstacle's two rows for braking rows; so the warm start keys rows by source. (On the
    reference step, where the rows are objects; the compiled agent step makes the same rows, and
    its closed loops equal these bit for bit, warm starts included: tests/test_agent_step.py.)"""
    import swarmpc
    from swarmpc.bench import truncated
    from swarmpc.control.planar import PlanarMPC

    seen = []
    real = PlanarMPC.update

    def recording(self, *args, **kwargs):
        seen.append((self, args[8]))  # halfspaces
        return real(self, *args, **kwargs)

    PlanarMPC.update = recording
    try:
        kinds = set()
        for name in ("moving_obstacle", "lossy_comms", "agent_failure"):
            sc = truncated(load_scenario(name), 200)
            seen.clear()
            sim = swarmpc.Simulation(sc, integrator="rk4")
            for agent in sim.agents:
                through_solver(agent)  # the reference step: the rows as objects
            sim.run()
            owner = {id(a.planar): a.id for a in sim.agents}
            n, m = len(sc.agents), len(sc.obstacles)
            for mpc, hs in seen:
                if not len(hs):
                    continue
                kinds.update(hs.kind.tolist())
                src, kind = hs.source, hs.kind
                agent, obstacle, braking = kind == Kind.AGENT, kind == Kind.OBSTACLE, kind == Kind.BRAKING
                assert np.all((src[agent] >= 0) & (src[agent] < n) & (src[agent] != owner[id(mpc)]))
                assert np.all((src[obstacle] >= 0) & (src[obstacle] < m))
                assert np.all((src[braking] >= 0) & (src[braking] < 2 * m))
                keys = Counter(zip(kind.tolist(), src.tolist(), hs.step.tolist()))
                # one row per (kind, source, step), but for the near rows of a neighbour's older
                # plan pairs (the plan window), which share the newest pair's keys
                assert all(key[0] == Kind.AGENT and key[2] <= WINDOW_LAST_STEP for key, c in keys.items() if c > 1)
                assert mpc.n_keys_by_source > 0
    finally:
        PlanarMPC.update = real
    assert kinds == {Kind.AGENT, Kind.OBSTACLE, Kind.BRAKING}
