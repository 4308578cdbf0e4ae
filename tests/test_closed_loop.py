"""Closed loop: the paper's two cases run to the end, safely, and meet Table V within 10 %.

Every figure is recomputed here from the written trajectory.csv with plain NumPy
(tests/independent.py), not taken from metrics.json nor from the library's metric functions.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc import Simulation, SimulationResult, load_scenario
from swarmpc.metrics import PAPER_TABLE_V

from independent import (closest_approach_bound, closest_pair_per_step, obstacle_approach_bound,
                         obstacle_gap_per_step, read_trajectory, trajectory_positions)

TOLERANCE = 1.10  # "no worse than the paper's by more than 10 %"


@pytest.fixture(scope="module", params=["case1", "case2"])
def flown(request, tmp_path_factory):
    """(name, the result as written to and read back from its run folder, the result in memory)."""
    out = tmp_path_factory.mktemp(request.param)
    res = Simulation(load_scenario(request.param)).run()
    res.save(out)
    return request.param, SimulationResult.load(out), res


@pytest.fixture(scope="module")
def run(flown):
    return flown[:2]


@pytest.fixture(scope="module")
def csv(run, tmp_path_factory):
    """The run's trajectory.csv, read here: {column: (K+1, N)}, and its positions (K+1, N, 3)."""
    name, res = run
    out = tmp_path_factory.mktemp(f"{name}_again")
    res.save(out)  # the loaded result written again: the same file
    traj = read_trajectory(out / "trajectory.csv")
    return traj, trajectory_positions(traj)


@pytest.mark.slow
def test_runs_to_the_end(run):
    name, res = run
    assert res.t.size == load_scenario(name).steps + 1
    assert np.all(np.isfinite(res.states))
    assert res.solver.planar_fallback.max() < 2 and res.solver.altitude_fallback.max() < 2  # no holds


@pytest.mark.slow
def test_no_collision_at_any_step(run, csv):
    _, res = run
    sep = closest_pair_per_step(csv[1])
    assert sep.min() >= 2 * res.scenario.vehicle.radius


@pytest.mark.slow
def test_no_collision_between_steps(run, csv):
    """The closest approach over each 20 ms interval, bounded from the samples and the thrust."""
    _, res = run
    traj, pos = csv
    v = res.scenario.vehicle
    assert closest_approach_bound(pos, traj["thrust"], v.mass, res.scenario.dt).min() >= 2 * v.radius
    if res.obstacle_radii.size:
        gap = obstacle_approach_bound(pos, res.obstacle_centers, res.obstacle_radii, v.radius, traj["thrust"],
                                      v.mass, v.gravity, res.scenario.dt)
        assert gap.min() >= 0.0


@pytest.mark.slow
def test_obstacle_clearance_non_negative(run, csv):
    _, res = run
    clearance = obstacle_gap_per_step(csv[1], res.obstacle_centers, res.obstacle_radii, res.scenario.vehicle.radius)
    assert clearance.min() >= 0.0


@pytest.mark.slow
def test_inputs_within_their_bounds(run, csv):
    """Table IV at every step, from the written inputs: |u_x|, |u_y| <= 0.2, |Delta u| <= 0.05,
    |f_t| <= 20 N; and the tilt stays small (the set-points are asin of bounded inputs)."""
    _, res = run
    traj, _ = csv
    sc = res.scenario
    for u in (traj["ux"], traj["uy"]):
        assert np.abs(u).max() <= sc.planar_mpc.input_bound + 1e-9
        assert np.abs(np.diff(u, axis=0)).max() <= sc.planar_mpc.delta_bound + 1e-9
    assert np.abs(traj["thrust"]).max() <= sc.altitude_mpc.thrust_bound + 1e-9
    assert np.abs(np.diff(traj["thrust"], axis=0)).max() <= sc.altitude_mpc.delta_bound + 1e-9
    assert np.degrees(np.abs(np.stack([traj["phi"], traj["theta"]])).max()) < 20.0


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
def test_metrics_json_matches_trajectory(run, csv):
    _, res = run
    traj, pos = csv
    sep = closest_pair_per_step(pos)
    assert res.metrics["min_separation"] == pytest.approx(sep.min(), abs=1e-6)
    assert res.metrics["collisions"] == int(np.sum(sep < 2 * res.scenario.vehicle.radius)) == 0
    gap = obstacle_gap_per_step(pos, res.obstacle_centers, res.obstacle_radii, res.scenario.vehicle.radius)
    if res.obstacle_radii.size:
        assert res.metrics["min_obstacle_clearance"] == pytest.approx(gap.min(), abs=1e-6)
    assert res.metrics["obstacle_violations"] == int(np.sum(gap < 0.0))
    for axis in "xyz":
        assert res.metrics["mse"][axis] == pytest.approx(np.mean((traj[axis] - traj[f"{axis}_ref"]) ** 2), rel=1e-6)


#: Table V figures of both cases (RK45 plant, in memory), as the controller computes them; the
#: figures of a changed implementation must stay within FIGURES_RTOL of these.
TABLE_V_FIGURES = {
    "case1": {"mse": [0.9415626438246698, 0.22392610140227553, 0.00791321476018195],
              "mean_distance": [0.7810532712591451, 0.6227455568074128, 0.5784480822155468],
              "min_separation": 0.6942429920577275},
    "case2": {"mse": [0.3659539919426173, 0.3790327645125508, 0.1551864081986566],
              "mean_distance": [0.9486911230204661, 0.6498205420019838, 0.8820300871199945],
              "min_separation": 0.7093943695339869},
}
FIGURES_RTOL = 1e-9


@pytest.mark.slow
def test_table_v_figures_are_pinned(flown):
    """MSE per axis, mean distance per agent and minimum separation, recomputed here with NumPy
    from the in-memory result, within 1e-9 relative of their pinned values."""
    name, _, res = flown
    want = TABLE_V_FIGURES[name]
    err = res.positions - res.reference
    np.testing.assert_allclose((err**2).mean(axis=0).mean(axis=0), want["mse"], rtol=FIGURES_RTOL, atol=0)
    np.testing.assert_allclose(np.linalg.norm(err, axis=2).mean(axis=0), want["mean_distance"],
                               rtol=FIGURES_RTOL, atol=0)
    assert closest_pair_per_step(res.positions).min() == pytest.approx(want["min_separation"], rel=FIGURES_RTOL)
