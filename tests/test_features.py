"""The features in the closed loop: offsets, moving obstacles, wind, imperfect links, failures.
Each on the real plant, checked from recorded states (distances computed by the tests)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc import Simulation, load_scenario
from swarmpc.scenario import loads_scenario, parse_scenario

from independent import closest_pair_per_step, obstacle_gap_per_step  # plain NumPy, not swarmpc.metrics


def with_changes_data(data: dict, **tables):
    data = dict(data)
    for key, value in tables.items():
        data[key] = value
    return parse_scenario(data)


def separation_ok(res) -> bool:
    return closest_pair_per_step(res.positions).min() >= 2 * res.scenario.vehicle.radius


def test_offsets_give_each_agent_its_own_reference():
    text = (
        'name = "off"\nduration = 6.0\n[reference]\ntype = "hover"\nposition = [0.0, 0.0, -1.0]\n'
        "[[agents]]\nstart = [0.0, -1.0, 0.0]\noffset = [0.0, -1.0, 0.0]\n"
        "[[agents]]\nstart = [0.0, 1.0, 0.0]\noffset = [0.0, 1.0, 0.0]\n"
    )
    res = Simulation(loads_scenario(text)).run()
    np.testing.assert_allclose(res.reference[-1], [[0.0, -1.0, -1.0], [0.0, 1.0, -1.0]])
    assert np.abs(res.positions[-1] - res.reference[-1]).max() < 0.1


def test_moving_obstacle_crossing_the_path_is_avoided():
    res = Simulation(load_scenario("moving_obstacle")).run()
    centers = res.obstacle_centers[:, 0]
    assert np.linalg.norm(centers[-1] - centers[0]) > 10.0  # it really moved
    clearance = obstacle_gap_per_step(res.positions, res.obstacle_centers, res.obstacle_radii, 0.3)
    assert clearance.min() >= 0.0
    assert separation_ok(res)


def test_wind_degrades_tracking_and_the_mpc_recovers():
    one = load_scenario("wind").model_dump(mode="json")
    one["agents"] = one["agents"][:1]  # one agent: no formation effects in the comparison
    calm = Simulation(with_changes_data(one, wind=None)).run()
    windy = Simulation(with_changes_data(one)).run()
    err_calm = np.linalg.norm(calm.positions - calm.reference, axis=2)[:, 0]
    err_windy = np.linalg.norm(windy.positions - windy.reference, axis=2)[:, 0]
    late = slice(err_windy.size // 2, None)
    assert err_windy[late].mean() > 1.5 * err_calm[late].mean()  # degraded ...
    assert err_windy[late].mean() < 0.5  # ... but the MPC keeps it near the reference
    assert windy.metrics["mse"]["x"] + windy.metrics["mse"]["y"] > calm.metrics["mse"]["x"] + calm.metrics["mse"]["y"]


def test_failed_agent_holds_and_is_avoided():
    sc = load_scenario("agent_failure")
    res = Simulation(sc).run()
    fail = sc.failures[0]
    k_fail = int(round(fail.time / sc.dt))
    track = res.positions[:, fail.agent]
    # it stops and returns to where it failed, then stays there
    assert np.linalg.norm(track[-1] - track[k_fail]) < 0.2
    assert np.linalg.norm(track[-100:] - track[-1], axis=1).max() < 0.1
    assert np.abs(res.reference[-1, fail.agent] - track[k_fail]).max() < 1e-9
    # the others flew past it (out and back) without touching
    others = [i for i in range(res.n_agents) if i != fail.agent]
    assert res.positions[:, others, 0].max() > track[k_fail, 0] + 1.0
    assert separation_ok(res)


def test_lossy_delayed_links_stay_safe():
    sc = load_scenario("lossy_comms")
    assert sc.communication.loss > 0 and sc.communication.delay_steps >= 1
    res = Simulation(sc).run()
    assert separation_ok(res)
    assert res.metrics["guarantee"]["unmet_plane_rows"] == 0  # delayed plan pairs' planes, rebuilt, were met
