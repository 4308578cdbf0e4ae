"""The separation, clearance and tracking figures of metrics.json, and the functions behind them,
against distances computed here from trajectory.csv with plain NumPy (tests/independent.py): on a
safe run, and on the same run with contacts put into it (so the counts have something to count)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from swarmpc import Simulation, SimulationResult
from swarmpc.metrics import compute_metrics, min_separation_per_step, obstacle_clearance_per_step, pair_distances
from swarmpc.scenario import loads_scenario

from independent import (closest_pair_per_step, euclidean, obstacle_gap_per_step, pairs_in_contact, read_trajectory,
                         trajectory_positions)

CROSSING = """name = "crossing"
duration = 4.0
[reference]
type = "line"
start = [0.0, 0.0, -1.0]
velocity = [0.6, 0.0, 0.0]
[[agents]]
start = [0.0, -0.7, -1.0]
[[agents]]
start = [0.0, 0.7, -1.0]
[[agents]]
start = [-0.7, 0.0, -1.2]
[[obstacles]]
center = [2.6, 0.3, -1.0]
radius = 0.4
"""
CSV_ABS = 1e-6  # m: trajectory.csv has 9 significant digits


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("crossing")
    Simulation(loads_scenario(CROSSING), integrator="rk4").run().save(out)
    return out


@pytest.fixture(scope="module")
def written(folder):
    """(trajectory.csv as a table, metrics.json, the result loaded back)."""
    traj = read_trajectory(folder / "trajectory.csv")
    metrics = json.loads((folder / "metrics.json").read_text())
    return traj, metrics, SimulationResult.load(folder)


def squeezed(res: SimulationResult) -> SimulationResult:
    """The run with contacts put into it: agent 1 on agent 0 for ten steps (along x, y and z in
    turn), agent 2 on agent 1 for three, an agent inside the obstacle for four."""
    states = res.states.copy()
    for c, k in enumerate(range(40, 50)):
        states[k, 1, :3] = states[k, 0, :3] + 0.2 * np.eye(3)[c % 3] * (1 + c / 10)
    states[80:83, 2, :3] = states[80:83, 1, :3] + np.array([0.3, 0.3, 0.1])
    centre = res.obstacle_centers[120:124, 0]
    states[120:124, 0, :3] = centre + np.array([0.0, 0.5, 0.0])
    bad = dataclasses.replace(res, states=states, metrics={})
    bad.metrics.update(compute_metrics(bad))
    return bad


def test_metrics_json_separation_is_the_euclidean_one_from_the_csv(written):
    traj, metrics, res = written
    sep = closest_pair_per_step(trajectory_positions(traj))
    assert metrics["min_separation"] == pytest.approx(sep.min(), abs=CSV_ABS)
    assert metrics["collisions"] == int(np.sum(sep < 2 * res.scenario.vehicle.radius)) == 0
    assert sep.min() < 0.8  # the pairs did come near each other


def test_metrics_json_obstacle_clearance_from_the_csv(written):
    traj, metrics, res = written
    gap = obstacle_gap_per_step(trajectory_positions(traj), res.obstacle_centers, res.obstacle_radii,
                                res.scenario.vehicle.radius)
    assert metrics["min_obstacle_clearance"] == pytest.approx(gap.min(), abs=CSV_ABS)
    assert metrics["obstacle_violations"] == int(np.sum(gap < 0)) == 0
    assert gap.min() < 0.5  # it passed close


def test_metrics_json_tracking_figures_from_the_csv(written):
    traj, metrics, _ = written
    for axis in "xyz":
        err = traj[axis] - traj[f"{axis}_ref"]
        assert metrics["mse"][axis] == pytest.approx(np.mean(err**2), rel=1e-6, abs=1e-12)
    dist = np.sqrt(sum((traj[a] - traj[f"{a}_ref"]) ** 2 for a in "xyz")).mean(axis=0)
    np.testing.assert_allclose(metrics["mean_distance"], dist, rtol=1e-6)


def test_per_step_functions_match_the_independent_distances(written):
    _, _, res = written
    pos = res.positions
    ours = closest_pair_per_step(pos)
    theirs = min_separation_per_step(pos)
    assert theirs.shape == ours.shape
    np.testing.assert_allclose(theirs, ours, rtol=1e-12)
    pd = pair_distances(pos)
    for i in range(res.n_agents):
        for j in range(res.n_agents):
            want = np.inf if i == j else euclidean(pos[:, i] - pos[:, j])
            np.testing.assert_allclose(pd[:, i, j], want, rtol=1e-12)
    gap = obstacle_clearance_per_step(pos, res.obstacle_centers, res.obstacle_radii, res.scenario.vehicle.radius)
    np.testing.assert_allclose(gap, obstacle_gap_per_step(pos, res.obstacle_centers, res.obstacle_radii,
                                                          res.scenario.vehicle.radius), rtol=1e-12)


def test_contacts_are_counted_step_by_step(written):
    _, _, res = written
    bad = squeezed(res)
    pos, diameter = bad.positions, 2 * bad.scenario.vehicle.radius
    sep = closest_pair_per_step(pos)
    assert bad.metrics["min_separation"] == pytest.approx(sep.min(), rel=1e-12)
    assert bad.metrics["collisions"] == int(np.sum(sep < diameter)) == 13  # steps with a contact
    assert bad.metrics["guarantee"]["separation_violations"]["total"] == pairs_in_contact(pos, diameter)
    gap = obstacle_gap_per_step(pos, bad.obstacle_centers, bad.obstacle_radii, bad.scenario.vehicle.radius)
    assert bad.metrics["obstacle_violations"] == int(np.sum(gap < 0)) == 4
    assert bad.metrics["min_obstacle_clearance"] == pytest.approx(gap.min(), rel=1e-12)
    assert bad.metrics["guarantee"]["obstacle_violations"]["total"] == 4
