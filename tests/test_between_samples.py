"""No contact between two control steps: states are recorded at 50 Hz, the plant moves in between
(five inner steps of 4 ms each). The closest approach over each whole interval is bounded from
below from the recorded samples and the thrust alone (tests/independent.py), the bound is shown to
hold against the inner steps themselves (recorded here by wrapping the compiled inner loop), and
the check is shown to catch two agents that pass through each other between samples."""

from __future__ import annotations

import numpy as np
import pytest

import swarmpc.simulation as simulation
from swarmpc import Simulation
from swarmpc.scenario import loads_scenario

from independent import (closest_approach_bound, closest_pair_per_step, euclidean, obstacle_approach_bound,
                         read_trajectory, trajectory_positions)

CONVERGING = """name = "converging"
duration = 5.0
[reference]
type = "line"
start = [0.0, 0.0, -1.0]
velocity = [0.0, 0.0, 0.0]
[[agents]]
start = [-1.5, 0.0, -1.0]
[[agents]]
start = [1.5, 0.0, -1.0]
[[agents]]
start = [0.0, -1.5, -1.0]
[[agents]]
start = [0.0, 1.5, -1.0]
"""


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Four agents converging on one point (RK4 plant), with every inner step's positions."""
    inner = []
    real = simulation.pid_rk4_substeps

    def one_at_a_time(states, *args):
        *head, substeps = args[:10]
        ok = True
        for _ in range(substeps):
            ok = real(states, *head, 1, *args[10:])
            inner.append(states[:, :3].copy())
        return ok

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(simulation, "pid_rk4_substeps", one_at_a_time)
        sim = Simulation(loads_scenario(CONVERGING), integrator="rk4")
        res = sim.run()
    out = tmp_path_factory.mktemp("converging")
    res.save(out)
    sub = res.scenario.attitude.rate_multiple
    return res, read_trajectory(out / "trajectory.csv"), np.array(inner).reshape(res.t.size - 1, sub, res.n_agents, 3)


def test_inner_steps_are_recorded_and_end_on_the_samples(recorded):
    res, traj, inner = recorded
    assert inner.shape[1] == res.scenario.attitude.rate_multiple == 5  # 5 inner steps of 4 ms
    np.testing.assert_array_equal(inner[:, -1], res.positions[1:])  # the last inner step is the next sample
    moved = euclidean(inner[:, 0] - res.positions[:-1])
    assert moved.max() > 1e-3  # the inner steps are states of their own


def test_no_contact_between_samples(recorded):
    res, traj, _ = recorded
    sc = res.scenario
    bound = closest_approach_bound(trajectory_positions(traj), traj["thrust"], sc.vehicle.mass, sc.dt)
    assert bound.min() >= 2 * sc.vehicle.radius
    assert closest_pair_per_step(trajectory_positions(traj)).min() < 0.75  # they did press together


def test_the_bound_holds_at_every_inner_step(recorded):
    res, traj, inner = recorded
    sc = res.scenario
    bound = closest_approach_bound(res.positions, res.thrust, sc.vehicle.mass, sc.dt)
    n = res.n_agents
    for i in range(n):
        for j in range(i + 1, n):
            d = euclidean(inner[:, :, i] - inner[:, :, j])  # (K, 5)
            assert (d.min(axis=1) >= bound[:, i, j] - 1e-12).all()
            assert d.min() >= 2 * sc.vehicle.radius


def test_the_check_catches_agents_passing_through_each_other():
    """Two agents that swap places within one interval: 0.8 m apart at both samples, so a check
    at the samples sees nothing, but their straight paths cross."""
    positions = np.array([[[-0.4, 0.0, -1.0], [0.4, 0.0, -1.0]],
                          [[0.4, 0.01, -1.0], [-0.4, 0.0, -1.0]]])
    thrust = np.full((2, 2), 9.81)
    assert closest_pair_per_step(positions).min() > 0.6
    assert closest_approach_bound(positions, thrust, 1.0, 0.02)[0, 0, 1] < 0.6


def test_obstacle_clearance_between_samples_and_the_check_catches_a_pass_through():
    sc = loads_scenario('name = "late"\nduration = 5.0\n[reference]\ntype = "line"\nstart = [0.0, 0.0, -1.0]\n'
                        'velocity = [1.0, 0.0, 0.0]\n[[agents]]\nstart = [0.0, 0.0, -1.0]\n'
                        '[[obstacles]]\ncenter = [3.0, 0.05, -1.0]\nradius = 0.5\n')
    res = Simulation(sc, integrator="rk4").run()
    v = sc.vehicle
    bound = obstacle_approach_bound(res.positions, res.obstacle_centers, res.obstacle_radii, v.radius, res.thrust,
                                    v.mass, v.gravity, sc.dt)
    assert bound.min() >= 0.0
    assert res.positions[-1, 0, 0] > 3.5  # it got past
    # an agent jumping through the sphere within one interval: clear at both samples, not between
    jump = np.array([[[2.0, 0.0, -1.0]], [[4.0, 0.0, -1.0]]])
    centers = np.array([[[3.0, 0.0, -1.0]], [[3.0, 0.0, -1.0]]])
    assert bound.shape[2] == 1
    assert (euclidean(jump[:, 0] - centers[:, 0]) - 0.5 - v.radius > 0).all()
    assert obstacle_approach_bound(jump, centers, np.array([0.5]), v.radius, np.full((2, 1), 9.81), v.mass,
                                   v.gravity, sc.dt).min() < 0.0
