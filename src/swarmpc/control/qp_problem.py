"""The QP problem and solution types shared by the solver back ends (:mod:`.qp`, :mod:`.daqp_c`)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from ..kernels.qp_status import status_code


class QPStatus(str, Enum):
    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    FAILED = "failed"


@dataclass(frozen=True)
class QuadraticProgram:
    """A convex QP; shapes: H (n, n), f (n,), lb/ub (n,), A (m, n), lower/upper (m,), eq (m,) bool.

    ``row_keys`` (m,) int, optional: what each row stands for, as an index into the rows the
    problem's builder could have made (0..n_keys-1) before it left some out; a warm-started solver
    carries active rows over by key (see :class:`~.qp.DAQPSolver`)."""

    H: np.ndarray
    f: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    eq: np.ndarray
    row_keys: np.ndarray | None = None
    n_keys: int = 0

    @property
    def n(self) -> int:
        return self.f.size

    def objective(self, x: np.ndarray) -> float:
        return float(0.5 * x @ self.H @ x + self.f @ x)

    def violation(self, x: np.ndarray) -> float:
        """Largest violation of any bound or row (0 when feasible)."""
        ax = self.A @ x if self.A.size else np.zeros(0)
        parts = [self.lb - x, x - self.ub, self.lower - ax, ax - self.upper]
        return float(max(0.0, *(np.max(p) if p.size else 0.0 for p in parts)))


@dataclass(frozen=True)
class QPSolution:
    """x: (n,) solution (NaN-free whenever status is OPTIMAL); solve_time in s (wall, incl. call)."""

    x: np.ndarray
    status: QPStatus
    objective: float
    solve_time: float
    iterations: int


STATUS_BY_CODE = (QPStatus.OPTIMAL, QPStatus.INFEASIBLE, QPStatus.FAILED)


def _status_of(flag: int, finite: bool) -> QPStatus:
    """QPStatus of a DAQP exit flag (:func:`status_code`)."""
    return STATUS_BY_CODE[status_code(flag, finite)]
