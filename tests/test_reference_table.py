"""The reference tabulated per step block equals evaluating each step alone."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc.scenario import load_scenario


@pytest.mark.parametrize("name", ["case1", "case2", "hover", "lemniscate", "waypoints"])
def test_reference_table_is_each_steps_evaluation(name):
    """on_grid's table (GRID_BLOCK steps at a time) holds, per step k, what evaluating that step
    alone gives: t = k dt + dt j through _position / _velocity (a spiral through its kernel)."""
    from swarmpc.reference import GRID_BLOCK, Reference

    sc = load_scenario(name)
    ref = Reference(sc.reference, offset=(0.5, -0.25, 0.125))
    for k in [0, 1, GRID_BLOCK - 1, GRID_BLOCK, 3 * GRID_BLOCK + 5, 2, 1000]:
        t0 = k * sc.dt
        p, v = ref.on_grid(t0, sc.dt, 41)
        pe, ve = ref._grid(np.array([t0]), sc.dt, 41)
        np.testing.assert_array_equal(p, pe[0] + ref._offset)
        np.testing.assert_array_equal(v, ve[0])
        t = t0 + sc.dt * np.arange(41.0)
        np.testing.assert_allclose(p, ref.position(t), rtol=1e-14, atol=1e-14)
        assert not p.flags.writeable and not v.flags.writeable
        if not isinstance(sc.reference, type(load_scenario("case1").reference)):  # NumPy path: exactly
            np.testing.assert_array_equal(p, ref.position(t))
            np.testing.assert_array_equal(v, ref.velocity(t))
    p, _ = ref.on_grid(0.3 + 1e-7, sc.dt, 41)  # off the grid: evaluated alone
    np.testing.assert_allclose(p, ref.position(0.3 + 1e-7 + sc.dt * np.arange(41.0)), rtol=1e-14, atol=1e-14)
