"""control/packed.py: constants packed into two buffers come back as they went in, and a wrong
unpacking order is caught when an MPC is built."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from swarmpc.kernels.packed import Packed, item, mat, pack_checked, vec

ITEMS = (2.5, np.arange(6.0).reshape(2, 3), 7, np.array([3, 1, 4]), np.arange(4.0), np.ones((0, 2)),
         np.arange(6).reshape(3, 2), True)


@njit
def _unpack(f, i, lay):
    return (item(f, lay, 0), mat(f, lay, 1), item(i, lay, 2), vec(i, lay, 3), vec(f, lay, 4),
            mat(f, lay, 5), mat(i, lay, 6), item(i, lay, 7) != 0)


@njit
def _unpack_swapped(f, i, lay):  # items 3 and 4 read as each other's kind
    return (item(f, lay, 0), mat(f, lay, 1), item(i, lay, 2), vec(f, lay, 3), vec(i, lay, 4),
            mat(f, lay, 5), mat(i, lay, 6), item(i, lay, 7) != 0)


def test_items_come_back_with_their_values_shapes_and_kinds():
    got = _unpack(*pack_checked(ITEMS, _unpack))
    for g, want in zip(got, ITEMS):
        assert np.array_equal(g, want) and np.shape(g) == np.shape(want)
    assert got[1].dtype == np.float64 and got[6].dtype == np.int64 and got[7] is True


def test_views_share_the_buffers():
    packed = Packed(ITEMS)
    view = _unpack(*packed.args)[1]
    packed.floats[:] = -1.0
    assert np.all(view == -1.0)


def test_a_wrong_unpacking_order_is_caught():
    with pytest.raises(AssertionError, match="item 3"):
        pack_checked(ITEMS, _unpack_swapped)


def test_what_cannot_be_packed_says_so():
    with pytest.raises(TypeError, match="3 dimensions"):
        Packed([np.zeros((2, 2, 2))])
    with pytest.raises(TypeError, match="complex"):
        Packed([np.zeros(2, dtype=complex)])
