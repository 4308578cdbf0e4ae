"""Avoidance constraints as data: keep-out spheres (eqs. 20-21) and their linearisation.

A :class:`KeepOuts` row says "at prediction step h, stay at least ``distance`` from
``center``"; it is nonconvex. :func:`linearize` turns it into the half-space tangent to the
sphere seen from a linearisation point. Since the norm is convex,
n^T (p - c) >= d with |n| = 1 implies |p - c| >= d (Cauchy-Schwarz): the half-space is an
inner (safe) approximation of the keep-out for every p, not only near the linearisation point.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from enum import IntEnum
from functools import lru_cache

import numpy as np

from ..kernels.spheres import tangent_rows


class Kind(IntEnum):
    AGENT = 0  #: collision avoidance between agents, eq. (20)
    OBSTACLE = 1  #: obstacle avoidance, eq. (21)
    BRAKING = 2  #: safe formulation: the plan must end where it can still brake clear of obstacles


class _Rows:
    """Shared behaviour of row sets: every field is an array with one entry (row) per constraint."""

    _EMPTY: dict = {}  # one shared empty instance per class (row sets are immutable)

    @classmethod
    def empty(cls):
        if cls not in _Rows._EMPTY:
            shapes = {"center": (0, 3), "normal": (0, 3)}
            ints = {"step", "kind", "source"}
            _Rows._EMPTY[cls] = cls(**{
                f.name: np.zeros(shapes.get(f.name, (0,)), dtype=int if f.name in ints else float)
                for f in fields(cls)
            })
        return _Rows._EMPTY[cls]

    @classmethod
    def concat(cls, parts: list):
        parts = [p for p in parts if p.step.shape[0]]
        if not parts:
            return cls.empty()
        if len(parts) == 1:
            return parts[0]
        return cls(*[np.concatenate([getattr(p, name) for p in parts]) for name in _field_names(cls)])

    def __len__(self) -> int:
        return self.step.shape[0]


@lru_cache(maxsize=None)
def _field_names(cls) -> tuple[str, ...]:
    """The dataclass fields of a row set class, in order."""
    return tuple(f.name for f in fields(cls))


@dataclass(frozen=True)
class KeepOuts(_Rows):
    """m keep-out rows. step: (m,) in 1..Hp; center: (m, 3) m; distance: (m,) m; kind: (m,) Kind."""

    step: np.ndarray
    center: np.ndarray
    distance: np.ndarray
    kind: np.ndarray


@dataclass(frozen=True)
class HalfSpaces(_Rows):
    """m rows normal^T (p(step) + lead v(step)) >= offset in 3D. step: (m,); normal: (m, 3) unit;
    offset: (m,) m; lead: (m,) s, a look-ahead along the planned velocity (0 for a plain
    position row; > 0 for a braking row, see ``avoidance.braking_planes``). The vertical part of
    a look-ahead is ignored (the altitude plan is fixed in the x-y MPC). source: (m,) int, what
    the row is about among the rows of its kind and step (the neighbour's agent id; the
    obstacle's index; for braking rows 2 x the obstacle's index + which of its two rows), or -1
    when unknown: with it the solver carries a row's active-set guess from step to step even
    when other rows come or go (:func:`~swarmpc.kernels.planar_rows.planar_qp`)."""

    step: np.ndarray
    normal: np.ndarray
    offset: np.ndarray
    kind: np.ndarray
    lead: np.ndarray | None = None
    source: np.ndarray | None = None

    def __post_init__(self) -> None:
        """Missing leads are zero and missing sources -1; every array is made read-only, as the
        row set is immutable (and the x-y kernel then sees one array type only)."""
        if self.lead is None:
            object.__setattr__(self, "lead", np.zeros(self.step.size))
        if self.source is None:
            object.__setattr__(self, "source", np.full(self.step.size, -1, dtype=np.int64))
        for array in (self.step, self.normal, self.offset, self.kind, self.lead, self.source):
            array.setflags(write=False)


def row_norms(vectors: np.ndarray) -> np.ndarray:
    """np.linalg.norm(vectors, axis=1, keepdims=True) for a real (m, k) array: the same arithmetic
    (sqrt of the row sums of squares, as NumPy's norm evaluates it) without the dispatch."""
    return np.sqrt(np.add.reduce(vectors * vectors, axis=1, keepdims=True))


def linearize(keepouts: KeepOuts, around: np.ndarray) -> HalfSpaces:
    """Tangent half-spaces of the keep-outs seen from ``around`` (Hp, 3): row h uses around[h-1]."""
    if not len(keepouts):
        return HalfSpaces.empty()
    normal, offset = tangent_rows(around[keepouts.step - 1], keepouts.center, keepouts.distance)  # compiled
    return HalfSpaces(keepouts.step, normal, offset, keepouts.kind)


def keepout_distances(keepouts: KeepOuts, positions: np.ndarray) -> np.ndarray:
    """|p(step) - center| - distance for each row, positions (Hp, 3); >= 0 means satisfied."""
    if not len(keepouts):
        return np.zeros(0)
    return np.linalg.norm(positions[keepouts.step - 1] - keepouts.center, axis=1) - keepouts.distance
