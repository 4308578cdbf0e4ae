"""The simulator's own state: the attitude PIDs' integrals it holds, and a run that stops when
the plant state becomes non-finite."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc.scenario import load_scenario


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
