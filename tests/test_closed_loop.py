"""Closed loop: the paper's two cases run to the end, safely, and meet Table V within 10 %.

Every figure is recomputed here from the written trajectory.csv, not taken from metrics.json.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc import Simulation, SimulationResult, load_scenario
from swarmpc.metrics import PAPER_TABLE_V, min_separation_per_step, obstacle_clearance_per_step

TOLERANCE = 1.10  # "no worse than the paper's by more than 10 %"


@pytest.fixture(scope="module", params=["case1", "case2"])
def run(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param)
    Simulation(load_scenario(request.param)).run().save(out)
    return request.param, SimulationResult.load(out)


@pytest.mark.slow
def test_runs_to_the_end(run):
    name, res = run
    assert res.t.size == load_scenario(name).steps + 1
    assert np.all(np.isfinite(res.states))
    assert res.solver.planar_fallback.max() < 2 and res.solver.altitude_fallback.max() < 2  # no holds


@pytest.mark.slow
def test_no_collision_at_any_step(run):
    _, res = run
    sep = min_separation_per_step(res.positions)
    assert sep.min() >= 2 * res.scenario.vehicle.radius


@pytest.mark.slow
def test_obstacle_clearance_non_negative(run):
    _, res = run
    clearance = obstacle_clearance_per_step(
        res.positions, res.obstacle_centers, res.obstacle_radii, res.scenario.vehicle.radius
    )
    assert clearance.min() >= 0.0


@pytest.mark.slow
def test_table_v_within_ten_percent(run):
    name, res = run
    paper = PAPER_TABLE_V[name]
    err = res.positions - res.reference
    mse = (err**2).mean(axis=0).mean(axis=0)
    for axis, value in zip("xyz", mse):
        assert value <= TOLERANCE * paper["mse"][axis], (axis, value)
    dist = np.linalg.norm(err, axis=2).mean(axis=0)
    for i, value in enumerate(dist):
        assert value <= TOLERANCE * paper["mean_distance"][i], (i, value)


@pytest.mark.slow
def test_metrics_json_matches_trajectory(run):
    _, res = run
    sep = min_separation_per_step(res.positions).min()
    assert res.metrics["min_separation"] == pytest.approx(sep, abs=1e-6)
    assert res.metrics["collisions"] == 0
