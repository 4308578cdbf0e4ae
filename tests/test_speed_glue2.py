"""The simulator-side fast paths of the second glue pass equal, to the bit, the NumPy code they
replace (written out here as references)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc.scenario import load_scenario
from swarmpc.world import World


def near_reference(points, targets, detection_range, skip_self):
    """Who senses whom, as world.py computed it before: |target - point| (np.add.reduce of the
    squares) strictly below the range."""
    out = []
    for i, p in enumerate(points):
        d = np.sqrt(np.add.reduce((targets - p) * (targets - p), axis=1))
        idx = np.flatnonzero(d < detection_range)
        out.append(idx[idx != i] if skip_self else idx)
    return out


@pytest.mark.parametrize("n", [1, 3, 8, 40])
def test_sensing_is_the_numpy_distance_test(n):
    world = World(load_scenario("moving_obstacle"))
    rng = np.random.default_rng(n)
    for _ in range(20):
        pos, vel = rng.uniform(-4, 4, size=(n, 3)), rng.normal(size=(n, 3))
        pos[-1] = pos[0] + [3.0, 0.0, 0.0]  # exactly at the range: not sensed (strict <)
        got = world.sense_all_agents(pos, vel, 3.0)
        for i, want in enumerate(near_reference(pos, pos, 3.0, True)):
            np.testing.assert_array_equal(got[i].agents, want)
            np.testing.assert_array_equal(got[i].positions.reshape(-1, 3), pos[want])
            np.testing.assert_array_equal(got[i].velocities.reshape(-1, 3), vel[want])
            assert not got[i].positions.flags.writeable or not len(want)
        t = float(rng.uniform(0, 10))
        centers = world.centers(t)
        sensed, masks = world.sense_all_obstacles(pos, t, 3.0)
        for i, want in enumerate(near_reference(pos, centers, 3.0, False)):
            np.testing.assert_array_equal(np.flatnonzero(masks[i]), want)
            assert [float(o.radius) for o in sensed[i]] == [float(world.radii[m]) for m in want]
            for o, m in zip(sensed[i], want):
                np.testing.assert_array_equal(o.center, centers[m])
                np.testing.assert_array_equal(o.velocity, world.velocities[m])


def test_observe_a_block_of_agents_is_its_rows_of_all():
    sc = load_scenario("moving_obstacle")
    world = World(sc)
    rng = np.random.default_rng(1)
    states = rng.normal(size=(7, 12))
    vel = rng.normal(size=(7, 3))
    every, masks = world.observe(3, 0.06, states, vel, 3.0)
    some, some_masks = world.observe(3, 0.06, states, vel, 3.0, range(2, 5))
    for a, i in enumerate(range(2, 5)):
        np.testing.assert_array_equal(some[a].state, every[i].state)
        np.testing.assert_array_equal(some[a].neighbours.agents, every[i].neighbours.agents)
        np.testing.assert_array_equal(some_masks[a], masks[i])
    states[0, 0] += 1.0  # the reports are copies
    assert every[0].state[0] != states[0, 0]
    with pytest.raises(ValueError):
        every[0].state[0] = 0.0


@pytest.mark.parametrize("name", ["case1", "case2", "hover", "lemniscate", "waypoints"])
def test_reference_table_is_each_steps_evaluation(name):
    """on_grid's table (GRID_BLOCK steps at a time) holds, per step k, what evaluating that step
    alone gives: t = k dt + dt j through _position / _velocity (a spiral through its kernel)."""
    from swarmpc.reference import GRID_BLOCK, Reference

    sc = load_scenario(name)
    ref = Reference(sc.reference, offset=(0.5, -0.25, 0.125))
    for k in [0, 1, GRID_BLOCK - 1, GRID_BLOCK, 3 * GRID_BLOCK + 5, 2, 1000]:
        t0 = k * sc.dt
        p, v = ref.on_grid(t0, sc.dt, 41)
        pe, ve = ref._grid(np.array([t0]), sc.dt, 41)
        np.testing.assert_array_equal(p, pe[0] + ref._offset)
        np.testing.assert_array_equal(v, ve[0])
        t = t0 + sc.dt * np.arange(41.0)
        np.testing.assert_allclose(p, ref.position(t), rtol=1e-14, atol=1e-14)
        assert not p.flags.writeable and not v.flags.writeable
        if not isinstance(sc.reference, type(load_scenario("case1").reference)):  # NumPy path: exactly
            np.testing.assert_array_equal(p, ref.position(t))
            np.testing.assert_array_equal(v, ref.velocity(t))
    p, _ = ref.on_grid(0.3 + 1e-7, sc.dt, 41)  # off the grid: evaluated alone
    np.testing.assert_allclose(p, ref.position(0.3 + 1e-7 + sc.dt * np.arange(41.0)), rtol=1e-14, atol=1e-14)


def test_plan_message_packed_header_and_buffer():
    """``packed`` is the plan with its header, the same whether made from a plan or in a buffer,
    and survives pickling (a worker rebuilds it)."""
    import pickle

    from swarmpc.coordination.messages import PlanMessage, plan_buffer

    rng = np.random.default_rng(3)
    plan = rng.normal(size=(41, 3))
    buffer = plan_buffer(41)
    buffer[2:] = plan
    made = PlanMessage(4, 17, 0.34, plan, np.ones(3), 0.25)
    held = PlanMessage.in_buffer(4, 17, 0.34, buffer, np.ones(3), 0.25)
    for msg in (made, held, pickle.loads(pickle.dumps(held))):
        np.testing.assert_array_equal(msg.packed[0], [41, 17, 4])
        np.testing.assert_array_equal(msg.packed[1], [0.25, 0.0, 0.0])
        np.testing.assert_array_equal(msg.packed[2:], plan)
        np.testing.assert_array_equal(msg.positions, plan)
        assert (msg.sender, msg.step, msg.time, msg.radius) == (4, 17, 0.34, 0.25)
        assert not msg.packed.flags.writeable
    assert np.shares_memory(held.positions, buffer)


def test_wire_columns_make_equal_objects():
    """Commands and plans sent as columns come back with the same field values and types."""
    from swarmpc import wire
    from swarmpc.control.agent import AgentCommand
    from swarmpc.control.altitude import Fallback, MPCOutcome
    from swarmpc.control.qp import QPStatus
    from swarmpc.coordination.messages import PlanMessage

    rng = np.random.default_rng(5)

    def outcome(i):
        return MPCOutcome(rng.normal(size=2), rng.normal(size=6), rng.normal(size=(4, 2)), np.zeros(0),
                          QPStatus.OPTIMAL if i % 2 else QPStatus.INFEASIBLE, Fallback.NONE if i else Fallback.SOFT,
                          float(rng.random()), i, slack=0.1 * i)

    cmds = [AgentCommand(float(rng.random()), rng.normal(size=2), rng.normal(size=3), rng.normal(size=(5, 3)),
                         outcome(i), outcome(i + 1), i, 2 * i, {j: 3 for j in range(i)}, rng.normal(size=3))
            for i in range(4)]
    plans = [PlanMessage(i, 7, 0.14, rng.normal(size=(5 + i % 2, 3)), rng.normal(size=3), 0.2) for i in range(3)]
    for objects in (cmds, plans):
        back = wire.rows(pickle_round_trip(wire.columns(objects)))
        assert len(back) == len(objects)
        for a, b in zip(objects, back):
            assert type(a) is type(b)
            for name in a.__dataclass_fields__:
                va, vb = getattr(a, name), getattr(b, name)
                if isinstance(va, np.ndarray):
                    assert va.dtype == vb.dtype
                    np.testing.assert_array_equal(va, vb)
                elif isinstance(va, MPCOutcome):  # a NamedTuple: nested columns too
                    assert type(vb) is MPCOutcome
                    for f in va._fields:
                        np.testing.assert_array_equal(getattr(va, f), getattr(vb, f))
                        assert type(getattr(va, f)) is type(getattr(vb, f))
                else:
                    assert va == vb and type(va) is type(vb)
    np.testing.assert_array_equal(back[1].packed, plans[1].packed)  # __post_init__ ran


def pickle_round_trip(obj):
    import pickle

    return pickle.loads(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def test_a_workers_block_keeps_its_own_plans():
    """A worker is not sent back the plans its own agents made: it keeps them, and its agents
    compute what they would with every plan sent (the block of test_hosts, without its own)."""
    from swarmpc.bench import truncated
    from swarmpc.dynamics.rigid_body import inertial_velocities
    from swarmpc.control.agent import Observation
    from swarmpc.hosts import AgentInput, _Block
    from swarmpc.simulation import Simulation, vehicle_of

    sc = truncated(load_scenario("case1"), 30)
    sim = Simulation(sc, integrator="rk4")
    block = _Block(sc, vehicle_of(sc), "daqp", range(1, 3))  # agents 1, 2; agent 0 elsewhere
    block.remote = True
    block.handshake(sim.states)
    published = list(sim._published)
    for k in range(30):
        vel = inertial_velocities(sim.states)
        inputs = [AgentInput(i, Observation(k, sim.time, sim.states[i].copy(), velocity=vel[i]),
                             tuple((j, m.step) for j, m in sim.transport.receive(i).items())) for i in (1, 2)]
        block.receive([m for m in published if m.sender not in block.ids], k - 2)
        out = block.step(inputs)
        sim.step()
        published = list(sim._published)
        for i, (cmd, msg) in zip((1, 2), out):
            assert np.array_equal(cmd.plan, sim.recorder.recording.plans[k, i]) and msg.step == k


def test_local_pids_hold_the_simulators_integrals():
    from swarmpc.simulation import Simulation

    sim = Simulation(load_scenario("case1"), integrator="rk4")
    for _ in range(20):
        sim.step()
    assert np.any(sim._integral != 0.0)
    for agent in sim.agents:
        np.testing.assert_array_equal(agent.pid.integral, sim._integral[agent.id])
        assert np.shares_memory(agent.pid.integral, sim._integral)


def test_a_non_finite_plant_state_stops_the_run():
    """The compiled inner loop reports it (rk45 stops earlier: its step size collapses)."""
    from swarmpc.dynamics.state import S
    from swarmpc.simulation import Simulation

    sim = Simulation(load_scenario("case1"), integrator="rk4")
    sim.step()
    sim.states[1, S.V] = np.inf  # a body velocity blows up
    with pytest.raises(FloatingPointError, match="non-finite"):
        for _ in range(3):
            sim.step()
