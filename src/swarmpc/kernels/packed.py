"""An MPC's constants packed into three arrays, for compiled calls.

numba converts every array argument of a compiled function on every call (~0.1 µs each, see
``benchmarks/call_cost.py``); the x-y MPC's constants alone are 23 arrays. :class:`Packed` copies a
sequence of constants (floats, ints, bools and float or int arrays of one or two dimensions) end
to end into one float64 and one int64 buffer, with a layout table; compiled code reads item i
back from the buffer it went to with :func:`item`, :func:`vec` or :func:`mat` (views, no copy).
Each MPC's unpacking function lists its items in the order the MPC packs them, and the MPC
checks at construction that the unpacked items equal the originals (:func:`pack_checked`).
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from . import jit

#: columns of the layout table: which buffer (0 float, 1 int), offset, rows, columns (0: 1-D)
_BUF, _OFF, _ROWS, _COLS = 0, 1, 2, 3


class Packed:
    """``items`` end to end in ``floats`` (float64) and ``ints`` (int64), item i described by
    ``layout[i]`` = (buffer, offset, rows, columns); ``args`` is what compiled code takes."""

    def __init__(self, items: Sequence) -> None:
        floats, ints, layout = [], [], []
        n_f = n_i = 0
        for item in items:
            arr = np.asarray(item)
            integer = arr.dtype.kind in "iub"  # bools travel as ints
            if arr.ndim > 2 or arr.dtype.kind not in "iubf":
                raise TypeError(f"cannot pack {arr.dtype} of {arr.ndim} dimensions")
            flat = arr.reshape(-1).astype(np.int64 if integer else np.float64)
            offset = n_i if integer else n_f
            (ints if integer else floats).append(flat)
            n_i, n_f = (n_i + flat.size, n_f) if integer else (n_i, n_f + flat.size)
            rows, cols = (arr.shape + (0,))[:2] if arr.ndim else (1, 0)
            layout.append((int(integer), offset, rows, cols))
        self.floats = np.concatenate(floats) if floats else np.zeros(0)
        self.ints = np.concatenate(ints) if ints else np.zeros(0, dtype=np.int64)
        self.layout = np.array(layout, dtype=np.int64).reshape(-1, 4)
        self.args = (self.floats, self.ints, self.layout)


@jit(inline="always")
def item(buf, layout, i):
    """Item i as a scalar of ``buf`` (``floats`` or ``ints``, as packed)."""
    return buf[layout[i, _OFF]]


@jit(inline="always")
def vec(buf, layout, i):
    """Item i as an array (rows,) of ``buf``."""
    o = layout[i, _OFF]
    return buf[o:o + layout[i, _ROWS]]


@jit(inline="always")
def mat(buf, layout, i):
    """Item i as an array (rows, columns) of ``buf``."""
    o, r, c = layout[i, _OFF], layout[i, _ROWS], layout[i, _COLS]
    return buf[o:o + r * c].reshape((r, c))


def pack_checked(items: Sequence, unpack: Callable) -> tuple:
    """``Packed(items).args``, after checking that ``unpack`` gives back ``items``, item by item
    (the same values, shapes and kinds): the unpacking function and the packing order agree."""
    packed = Packed(items)
    got = unpack(*packed.args)
    if len(got) != len(items):
        raise AssertionError(f"unpacked {len(got)} items, packed {len(items)}")
    for i, (g, want) in enumerate(zip(got, items)):
        g, w = np.asarray(g), np.asarray(want)
        if g.shape != w.shape or (g.dtype.kind == "f") != (w.dtype.kind == "f") or not np.array_equal(g, w):
            raise AssertionError(f"item {i}: unpacked {g.dtype}{g.shape}, packed {w.dtype}{w.shape}")
    return packed.args
