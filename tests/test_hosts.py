"""Agents' controllers in worker processes (swarmpc.hosts): the same run, to the bit, as with
every controller in the simulator's process."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc import Simulation, load_scenario
from swarmpc.bench import grid_scenario, truncated
from swarmpc.control.agent import AgentController, Observation
from swarmpc.coordination.transport import LinkModelTransport
from swarmpc.hosts import AgentInput, _Block
from swarmpc.dynamics.rigid_body import inertial_velocities
from swarmpc.simulation import vehicle_of

KEYS = ("states", "plans", "thrust", "virtual", "setpoint", "reference", "plan_steps")


def run(sc, workers: int, transport=None):
    sim = Simulation(sc, integrator="rk4", workers=workers, transport=transport)
    assert sim.fleet.workers == min(workers, len(sc.agents))
    res = sim.run()
    return sim, res


@pytest.mark.parametrize("name, steps", [("lossy_comms", 150), ("agent_failure", 200), ("case2", 120)])
def test_workers_give_the_same_run(name, steps):
    """Delay and loss (plans delivered late, kept by the worker), a failing agent, obstacles."""
    sc = truncated(load_scenario(name), steps)
    _, one = run(sc, 1)
    for workers in (2, 3):
        sim, many = run(sc, workers)
        for key in KEYS:
            assert np.array_equal(getattr(one, key), getattr(many, key)), (workers, key)
        assert np.array_equal(one.solver.planar_slack, many.solver.planar_slack)
        assert len(sim.agents) < len(sc.agents)  # some controllers really were elsewhere


def test_workers_on_a_swarm_with_limited_links():
    sc = grid_scenario(12, 40, comm_range=2.0)
    _, one = run(sc, 1, LinkModelTransport(12, sc.communication))
    _, two = run(sc, 2, LinkModelTransport(12, sc.communication))
    for key in KEYS:
        assert np.array_equal(getattr(one, key), getattr(two, key)), key


def test_a_worker_error_is_reported(monkeypatch):
    """An exception in a worker's controller reaches the simulator with the worker's traceback."""
    sc = truncated(load_scenario("case1"), 5)
    real = AgentController.update

    def broken(self, obs, inbox):
        if self.id == 2 and obs.step == 3:
            raise ValueError("controller of agent 2 broke")
        return real(self, obs, inbox)

    monkeypatch.setattr(AgentController, "update", broken)  # the forked worker inherits it
    sim = Simulation(sc, integrator="rk4", workers=2)
    with pytest.raises(RuntimeError, match="controller of agent 2 broke"):
        sim.run()
    sim.fleet.close()


def test_block_with_plan_keys_equals_inboxes_and_forgets_old_plans():
    """What a worker does: plans sent once, inboxes as (sender, step) keys; old plans no inbox
    holds are forgotten."""
    sc = truncated(load_scenario("case1"), 40)
    sim = Simulation(sc, integrator="rk4")
    block = _Block(sc, vehicle_of(sc), "daqp", range(3))
    block.handshake(sim.states)
    published = list(sim._published)
    for k in range(40):
        inputs = []
        for i in range(3):
            inbox = sim.transport.receive(i)
            obs = Observation(k, sim.time, sim.states[i].copy(), velocity=inertial_velocities(sim.states)[i])
            inputs.append(AgentInput(i, obs, inbox))
        block.receive(published, k - 2)
        keyed = block.step([AgentInput(x.agent, x.observation, tuple((j, m.step) for j, m in x.inbox.items()))
                            for x in inputs])
        sim.step()
        published = list(sim._published)
        for i, (cmd, msg) in enumerate(keyed):
            assert np.array_equal(cmd.plan, sim.recorder.recording.plans[k, i]) and msg.step == k
        assert len(block.plans) <= 3 * 3  # plans of the last steps only
