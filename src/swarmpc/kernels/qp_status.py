"""DAQP exit flags as status codes, for compiled steps (:mod:`swarmpc.control.qp_problem`)."""

from __future__ import annotations

from . import jit


@jit
def status_code(flag, finite):
    """A DAQP exit flag as an index into :data:`STATUS_BY_CODE` (1, 2: optimal, soft optimal,
    if x is finite; -1: infeasible; else failed): compiled steps return it, Python reads it."""
    if flag == 1 or flag == 2:
        return 0 if finite else 2
    return 1 if flag == -1 else 2

