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

import daqp
import numpy as np

from ..kernels import daqp_c
from .blas import blas_threads
from .qp_problem import QPSolution, QPStatus, QuadraticProgram, _status_of

__all__ = ["DAQPSolver", "QPSolution", "QPStatus", "QuadraticProgram", "SLSQPSolver", "blas_threads",
           "daqp_c_available", "make_solver", "qp_constraints", "slsqp_minimize"]
daqp_c_available = daqp_c.daqp_c_available

_DAQP_EQ = 5  # DAQP "sense" flag for an equality row

#: Default of :class:`DAQPSolver`'s ``warm_start`` (on: the planar QP then needs ~1 active-set
#: iteration instead of ~29; the optimum is the same to rounding, not to the bit).
DAQP_WARM_START = True

#: OpenBLAS threads while SciPy's SLSQP runs (None: leave OpenBLAS's own setting). SLSQP calls BLAS
#: on small matrices, and OpenBLAS's default of a thread per core spin-waits for a core another
#: process holds (10-16x slower when the other core is busy, no faster when idle); one thread
#: gives the same numbers (the matrices are below OpenBLAS's threading thresholds).
SLSQP_BLAS_THREADS: int | None = 1


class DAQPSolver:
    """DAQP back end: dense, warm-startable, exact active set; tolerances tightened.

    ``backend``: "c" calls DAQP's C entry point ``daqp_quadprog`` directly from compiled code
    (:mod:`.daqp_c`: preallocated buffers, no Python objects per call);
    "python" goes through ``daqp.solve`` (the package's Cython binding); "auto" (default) takes
    "c" when the installed DAQP passed the layout self-check (:func:`daqp_c_available`). Both
    call the same C function with the same data and settings, so their results are identical.

    ``warm_start`` (default :data:`DAQP_WARM_START`, on with the C backend): start each solve
    from the active set of the solver's previous optimal solve with the same n: all of it when
    the number of rows m is the same too (rows are assumed to keep their meaning between
    consecutive MPC steps; when they do not, DAQP only needs more iterations), otherwise that of
    the simple bounds only. Same optimum up to rounding (~1e-14 on Case 1), not bit-identical to
    a cold start (``benchmarks/warm_keys.py`` measures it).

    After each solve, ``last_c_time`` holds DAQP's own setup + solve time (s) of that call,
    measured inside the C library (it is built with PROFILING).
    """

    name = "daqp"

    def __init__(self, primal_tol: float = 1e-9, backend: str = "auto", warm_start: bool | None = None) -> None:
        self.settings = {"primal_tol": primal_tol, "eps_prox": 0.0, "iter_limit": 2000}
        if backend == "auto":
            backend = "c" if daqp_c_available() else "python"
        elif backend == "c" and not daqp_c_available():
            raise RuntimeError(f"DAQP's C API is not usable here: {daqp_c.reason()}")
        elif backend not in ("c", "python"):
            raise ValueError(f"unknown DAQP backend {backend!r}; expected 'auto', 'c' or 'python'")
        self.backend = backend
        self.last_c_time = 0.0
        self.warm_start = (DAQP_WARM_START and backend == "c") if warm_start is None else warm_start
        if self.warm_start and backend != "c":
            raise ValueError("warm_start needs the C backend")
        self._c = daqp_c.DaqpCall(self.settings, self.warm_start) if backend == "c" else None

    @property
    def c_call(self) -> "daqp_c.DaqpCall | None":
        """The C path's structs, buffers and warm slots (None with the Python binding); the MPCs'
        compiled steps (:mod:`.compiled_mpc`) solve through it."""
        return self._c

    def solve(self, qp: QuadraticProgram, x0: np.ndarray | None = None) -> QPSolution:
        if self._c is not None:
            return self._c.solve(self, qp)
        return self._solve_python(qp)

    def _solve_python(self, qp: QuadraticProgram) -> QPSolution:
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
        self.last_c_time = float(info.get("setup_time", 0.0)) + float(info.get("solve_time", 0.0))
        x = np.asarray(x, dtype=float)
        status = _status_of(int(flag), bool(np.all(np.isfinite(x))))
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
    from scipy.optimize import minimize  # (the slsqp mode only: DAQP runs never import SciPy's optimizers)

    with blas_threads(SLSQP_BLAS_THREADS):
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
