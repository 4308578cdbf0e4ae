"""The built-in scenarios do what their descriptions say, run through the CLI and checked from
the trajectory.csv they write (distances computed here, tests/independent.py); and a campaign's
``--set`` changes what its trials fly, not only what campaign.json says."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from swarmpc import Simulation, load_scenario
from swarmpc.campaign.generator import scenario_data
from swarmpc.cli import main
from swarmpc.scenario import parse_scenario

from independent import closest_approach_bound, closest_pair_per_step, euclidean, read_trajectory, trajectory_positions


BUILT_INS = ("hover", "lemniscate", "waypoints")


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    """name -> (scenario, trajectory.csv table, positions (K+1, N, 3), references (K+1, N, 3))."""
    out = {}
    for name in BUILT_INS:
        folder = tmp_path_factory.mktemp(name)
        rc = main(["run", name, "--integrator", "rk4", "--no-plots", "--quiet", "--out", str(folder)])
        assert rc == 0
        traj = read_trajectory(folder / "trajectory.csv")
        ref = np.stack([traj["x_ref"], traj["y_ref"], traj["z_ref"]], axis=-1)
        out[name] = (load_scenario(name), traj, trajectory_positions(traj), ref)
    return out


@pytest.mark.parametrize("name", BUILT_INS)
def test_every_built_in_is_safe_at_and_between_steps(flights, name):
    sc, traj, pos, _ = flights[name]
    assert pos.shape[0] == sc.steps + 1 and np.isfinite(pos).all()
    diameter = 2 * sc.vehicle.radius
    assert closest_pair_per_step(pos).min() >= diameter
    assert closest_approach_bound(pos, traj["thrust"], sc.vehicle.mass, sc.dt).min() >= diameter
    assert np.abs(np.stack([traj["ux"], traj["uy"]])).max() <= sc.planar_mpc.input_bound + 1e-9


def test_hover_takes_off_and_holds_around_the_point(flights):
    sc, _, pos, _ = flights["hover"]
    point = np.array(sc.reference.position)
    assert (pos[0, :, 2] == 0.0).all()  # on the ground at the start
    assert np.abs(pos[-1, :, 2] - point[2]).max() < 0.05  # at the hover altitude
    assert euclidean(pos[-1] - point).max() < 0.7  # every agent near the shared point ...
    assert np.linalg.norm(pos[-1].mean(axis=0) - point) < 0.2  # ... arranged around it
    assert closest_pair_per_step(pos[-1:])[0] < 0.8  # pressed together as close as allowed
    speed = euclidean(pos[-1] - pos[-2]) / sc.dt
    assert speed.max() < 0.05  # holding still


def test_lemniscate_flies_the_figure_eight(flights):
    sc, _, pos, ref = flights["lemniscate"]
    size = sc.reference.size
    late = slice(pos.shape[0] // 3, None)  # after the climb
    assert euclidean(pos[late] - ref[late]).mean(axis=0).max() < 0.8  # every agent keeps up
    centre = pos[late].mean(axis=1)  # the swarm's centre follows the figure's
    assert euclidean(centre - ref[late].mean(axis=1)).mean() < 0.3
    assert centre[:, 0].max() > 0.8 * size and centre[:, 0].min() < -0.8 * size  # both lobes, x to +-size
    assert centre[:, 1].max() > 0.6 * size / 2 and centre[:, 1].min() < -0.6 * size / 2
    # the figure eight's node: half way round, the centre goes from the +x lobe to the -x one
    # through (about) the figure's centre
    node = np.flatnonzero(np.diff(np.sign(centre[:, 0])) < 0)
    assert node.size >= 1
    assert np.abs(centre[node, 1] - sc.reference.center[1]).min() < 0.5  # (lagging ~0.15 s at ~2 m/s)


def test_waypoints_visits_each_point_on_time_and_stops_at_the_last(flights):
    sc, _, pos, _ = flights["waypoints"]
    points, times = np.array(sc.reference.points), sc.reference.times
    for point, t in list(zip(points, times))[1:]:  # (the first one is reached during the climb)
        k = int(round(t / sc.dt))
        assert np.linalg.norm(pos[k].mean(axis=0) - point) < 0.6, (point, t)
    assert np.linalg.norm(pos[-1].mean(axis=0) - points[-1]) < 0.2
    assert (euclidean(pos[-1] - pos[-2]) / sc.dt).max() < 0.1  # stopped


def _trials(folder):
    with (folder / "trials.csv").open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_campaign_set_changes_what_the_trials_fly(tmp_path):
    """``--set planar_mpc.input_bound=0.08``: the trial flies as the same generated scenario with
    that key set by hand, and not as the one without it."""
    args = ["campaign", "--agents", "2", "--trials", "1", "--duration", "3", "--formulation", "safe",
            "--workers", "1", "--quiet"]
    assert main(args + ["--set", "planar_mpc.input_bound=0.08", "--out", str(tmp_path / "set")]) == 0
    assert main(args + ["--out", str(tmp_path / "plain")]) == 0
    meta = json.loads((tmp_path / "set" / "campaign.json").read_text())
    (row,), (plain,) = _trials(tmp_path / "set"), _trials(tmp_path / "plain")
    data = scenario_data(int(row["seed"]), 2, int(row["trial"]), 3.0, "safe")
    data.setdefault("planar_mpc", {})["input_bound"] = 0.08
    by_hand = Simulation(parse_scenario(data)).run()
    assert np.abs(by_hand.virtual).max() <= 0.08 + 1e-12
    dist = np.linalg.norm(by_hand.positions - by_hand.reference, axis=2)
    assert float(row["mean_distance"]) == pytest.approx(float(dist.mean()), rel=1e-9)
    assert float(row["min_separation"]) == pytest.approx(by_hand.metrics["min_separation"], rel=1e-9)
    assert float(plain["mean_distance"]) != pytest.approx(float(row["mean_distance"]), rel=1e-3)
    assert meta["overrides"] == [["planar_mpc", "input_bound", 0.08]]
