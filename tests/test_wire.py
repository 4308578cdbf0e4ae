"""Between processes: commands and plans sent as columns come back equal, and a worker's block
of agents keeps its own plans."""

from __future__ import annotations

import numpy as np

from swarmpc.scenario import load_scenario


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
