"""Quadratic programs and the solvers behind the MPCs.

One problem type, :class:`QuadraticProgram`,

    minimise   0.5 x^T H x + f^T x
    subject to lb <= x <= ub                       (simple bounds)
               lower <= A x <= upper               (rows; equality where lower == upper and eq)

and interchangeable back ends: DAQP (default, a dual active-set solver in C) and SciPy's
SLSQP (the paper's SQP family). quadprog is used as an independent reference in the tests.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import Enum

import daqp
import numpy as np
from scipy.optimize import minimize

_DAQP_EQ = 5  # DAQP "sense" flag for an equality row


class QPStatus(str, Enum):
    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    FAILED = "failed"


@dataclass(frozen=True)
class QuadraticProgram:
    """A convex QP; shapes: H (n, n), f (n,), lb/ub (n,), A (m, n), lower/upper (m,), eq (m,) bool."""

    H: np.ndarray
    f: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    eq: np.ndarray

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


class DAQPSolver:
    """DAQP back end: dense, warm-startable, exact active set; tolerances tightened."""

    name = "daqp"

    def __init__(self, primal_tol: float = 1e-9) -> None:
        self.settings = {"primal_tol": primal_tol, "eps_prox": 0.0, "iter_limit": 2000}

    def solve(self, qp: QuadraticProgram, x0: np.ndarray | None = None) -> QPSolution:
        n = qp.n
        upper = np.concatenate((qp.ub, qp.upper))
        lower = np.concatenate((qp.lb, qp.lower))
        sense = np.zeros(upper.size, dtype=np.int32)
        sense[n:][qp.eq] = _DAQP_EQ
        t0 = time.perf_counter()
        x, fval, flag, info = daqp.solve(
            np.ascontiguousarray(qp.H), np.ascontiguousarray(qp.f), np.ascontiguousarray(qp.A),
            upper, lower, sense, **self.settings,
        )
        elapsed = time.perf_counter() - t0
        if flag == 1 or flag == 2:
            status = QPStatus.OPTIMAL
        elif flag == -1:
            status = QPStatus.INFEASIBLE
        else:
            status = QPStatus.FAILED
        x = np.asarray(x, dtype=float)
        if status is QPStatus.OPTIMAL and not np.all(np.isfinite(x)):
            status = QPStatus.FAILED
        return QPSolution(x, status, float(fval), elapsed, int(info.get("iterations", 0)))


class SLSQPSolver:
    """SciPy SLSQP on the same QP (slow; the paper's SQP family, and a reference)."""

    name = "slsqp"

    def __init__(self, tol: float = 1e-10, maxiter: int = 200) -> None:
        self.tol = tol
        self.maxiter = maxiter

    def solve(self, qp: QuadraticProgram, x0: np.ndarray | None = None) -> QPSolution:
        start = np.zeros(qp.n) if x0 is None else np.clip(x0, qp.lb, qp.ub)
        t0 = time.perf_counter()
        res = slsqp_minimize(qp, start, qp_constraints(qp), self.tol, self.maxiter)
        elapsed = time.perf_counter() - t0
        x = np.asarray(res.x, dtype=float)
        ok = bool(res.success) and np.all(np.isfinite(x)) and qp.violation(x) < 1e-6
        status = QPStatus.OPTIMAL if ok else (QPStatus.INFEASIBLE if res.status == 4 else QPStatus.FAILED)
        return QPSolution(x, status, qp.objective(x), elapsed, int(res.nit))


def slsqp_minimize(qp: QuadraticProgram, x0: np.ndarray, constraints: list[dict], tol: float, maxiter: int):
    """SciPy SLSQP on the QP's objective (plus any extra constraints), in scaled variables.

    The slack penalties make the Hessian's diagonal span ~1e-3..1e8, where SLSQP stops at its
    starting point. With x = D y, D = diag(H)^-1/2, the scaled Hessian has a unit diagonal;
    the minimiser is unchanged. Returns SciPy's result with ``x`` mapped back.
    """
    d = 1.0 / np.sqrt(np.maximum(np.abs(np.diag(qp.H)), 1e-12))
    H, f = qp.H * np.outer(d, d), qp.f * d
    scaled = []
    for con in constraints:
        fun, jac = con["fun"], con["jac"]
        scaled.append({
            "type": con["type"],
            "fun": lambda y, fun=fun: fun(d * y),
            "jac": lambda y, jac=jac: np.atleast_2d(jac(d * y)) * d,
        })
    res = minimize(
        lambda y: 0.5 * y @ H @ y + f @ y, x0 / d, jac=lambda y: H @ y + f, method="SLSQP",
        bounds=list(zip(qp.lb / d, qp.ub / d)), constraints=scaled,
        options={"ftol": tol, "maxiter": maxiter},
    )
    res.x = d * res.x
    return res


def qp_constraints(qp: QuadraticProgram) -> list[dict]:
    """The QP's rows as SciPy constraint dicts (for SLSQP)."""
    cons: list[dict] = []
    if not qp.A.size:
        return cons
    A, lo, up, eq = qp.A, qp.lower, qp.upper, qp.eq
    if eq.any():
        Ae, be = A[eq], lo[eq]
        cons.append({"type": "eq", "fun": lambda x, Ae=Ae, be=be: Ae @ x - be, "jac": lambda x, Ae=Ae: Ae})
    ineq = ~eq
    lo_rows = ineq & np.isfinite(lo)
    up_rows = ineq & np.isfinite(up)
    if lo_rows.any():
        Al, bl = A[lo_rows], lo[lo_rows]
        cons.append({"type": "ineq", "fun": lambda x, Al=Al, bl=bl: Al @ x - bl, "jac": lambda x, Al=Al: Al})
    if up_rows.any():
        Au, bu = A[up_rows], up[up_rows]
        cons.append({"type": "ineq", "fun": lambda x, Au=Au, bu=bu: bu - Au @ x, "jac": lambda x, Au=Au: -Au})
    return cons


def make_solver(kind: str) -> DAQPSolver | SLSQPSolver:
    """A QP back end by name: "daqp" or "slsqp"."""
    if kind == "daqp":
        return DAQPSolver()
    if kind == "slsqp":
        return SLSQPSolver()
    raise ValueError(f"unknown solver {kind!r}; expected 'daqp' or 'slsqp'")
