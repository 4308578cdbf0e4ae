"""Sensing: who and what each agent's range sensor reports, computed for all agents at once,
equals the plain distance test (written out here as the reference)."""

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
