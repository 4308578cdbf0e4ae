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
    a cold start.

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
        res = slsqp_minimize(qp, start, qp_constraints(qp), self.tol, self.maxiter, polish=True)
        elapsed = time.perf_counter() - t0
        x = np.asarray(res.x, dtype=float)
        ok = bool(res.success) and np.all(np.isfinite(x)) and qp.violation(x) < 1e-6
        status = QPStatus.OPTIMAL if ok else (QPStatus.INFEASIBLE if res.status == 4 else QPStatus.FAILED)
        return QPSolution(x, status, qp.objective(x), elapsed, int(res.nit))


def slsqp_minimize(qp: QuadraticProgram, x0: np.ndarray, constraints: list[dict], tol: float, maxiter: int,
                   polish: bool = False):
    """SciPy SLSQP on the QP's objective (plus any extra constraints), in whitened variables.

    SLSQP does not take a Hessian: it builds a quasi-Newton one, starting from the identity. The
    planar QP's Hessian is ill-conditioned (its diagonal spans ~1e-3..1e8, cond ~1e5 even with a
    unit diagonal), and from the identity SLSQP stopped well short of the optimum (u_y 0.035
    against DAQP's 0.067, a ~5 % higher cost, reported as a success). So it runs in y with x = T y
    (:func:`_whitening`): the objective's Hessian in y is the identity on the variables H couples
    (the moves), so SLSQP's quasi-Newton model is exact from the start; the variables H does not
    couple (the slacks) are only scaled, and keep their bounds as bounds. The bounds of the
    whitened variables become linear rows in y; every row is scaled to a unit gradient. The cost
    is taken relative to its value at the start: near the optimum its values are then the
    improvement, not the difference of two large numbers (the slack penalties make it ~1e7).

    SLSQP then ends within ~1e-6 of the optimum, often with "Positive directional derivative for
    linesearch" (rounding). With ``polish`` (``constraints`` must then be the QP's own rows,
    :func:`qp_constraints`), the rows active at its point are solved as equalities
    (:func:`_polished`); when that point is feasible and its multipliers are non-negative it is
    the optimum (the KKT conditions hold) and is returned as a success. SLSQP also stops, now and
    then, at a point it calls a success that is not the optimum (from a warm start on the move
    bounds: 0.016 off); when the polish fails it runs once more from x = 0, and when that fails
    too the result is not a success. The minimiser is unchanged. Returns SciPy's result with
    ``x`` mapped back (``fun``: the cost less its value at the run's start).
    """
    res = _slsqp(qp, x0, constraints, tol, maxiter)
    if not polish:
        return res
    for attempt in range(2):  # from x0, then (SLSQP can stop at a wrong point it calls a success) from 0
        x = _polished(qp, res.x) if np.all(np.isfinite(res.x)) else None
        if x is not None:
            res.x, res.success, res.status = x, True, 0
            res.message = f"{res.message} (polished: the KKT conditions hold)"
            return res
        if attempt == 0:
            res = _slsqp(qp, np.zeros(qp.n), constraints, tol, maxiter)
    res.success, res.message = False, f"{res.message} (not polished: the KKT conditions do not hold)"
    return res


def _slsqp(qp: QuadraticProgram, x0: np.ndarray, constraints: list[dict], tol: float, maxiter: int):
    """One SLSQP run of :func:`slsqp_minimize`, whitened, from x0."""
    t, mixed = _whitening(qp.H)
    H, f = t.T @ qp.H @ t, t.T @ qp.f
    cons = []
    for con in constraints:
        fun, jac = con["fun"], con["jac"]
        cons.append({
            "type": con["type"],
            "fun": lambda y, fun=fun: fun(t @ y),
            "jac": lambda y, jac=jac: np.atleast_2d(jac(t @ y)) @ t,
        })
    low, up = np.isfinite(qp.lb) & mixed, np.isfinite(qp.ub) & mixed
    if low.any():
        tl, bl = t[low], qp.lb[low]
        cons.append({"type": "ineq", "fun": lambda y: tl @ y - bl, "jac": lambda y: tl})
    if up.any():
        tu, bu = t[up], qp.ub[up]
        cons.append({"type": "ineq", "fun": lambda y: bu - tu @ y, "jac": lambda y: -tu})
    scale = np.diag(t)
    bounds = [(None, None) if m else (lo / s, hi / s) for m, lo, hi, s in zip(mixed, qp.lb, qp.ub, scale)]
    from scipy.optimize import minimize  # (the slsqp mode only: DAQP runs never import SciPy's optimizers)

    y0 = np.linalg.solve(t, np.clip(x0, qp.lb, qp.ub))
    g0 = H @ y0 + f
    cons = [_unit_rows(con, y0) for con in cons]
    with blas_threads(SLSQP_BLAS_THREADS):
        res = minimize(
            lambda y: 0.5 * (y - y0) @ H @ (y - y0) + g0 @ (y - y0), y0, jac=lambda y: H @ (y - y0) + g0,
            method="SLSQP", bounds=bounds, constraints=cons, options={"ftol": tol, "maxiter": maxiter},
        )
    res.x = np.clip(t @ res.x, qp.lb, qp.ub)
    return res


#: :func:`_polished`: a row is taken as active within ACTIVE of its bound (relative to the norm of
#: its gradient); the polished point must meet every row to FEASIBLE and its multipliers must be
#: at least -STATIONARY (absolute: the slack penalties' multipliers reach 1e8, the moves' ~1e-2);
#: at most ROUNDS changes of the working set.
POLISH_ACTIVE, POLISH_FEASIBLE, POLISH_STATIONARY, POLISH_ROUNDS = 1e-5, 1e-9, 1e-7, 60


def _polished(qp: QuadraticProgram, x: np.ndarray) -> np.ndarray | None:
    """The QP's optimum from a point near it, or None. The rows (bounds included) active at ``x``
    are the working set; solved as equalities with the cost (the KKT system) they give a point
    and multipliers: a violated row joins the set (the most violated first), a row with a negative
    multiplier leaves it (the most negative first), until the point is feasible with non-negative
    multipliers: the KKT conditions hold, and the QP being convex it is the optimum. SLSQP's point
    usually has the right set already (no change); None when the set does not settle."""
    n = qp.n
    eye = np.eye(n)
    eq = qp.eq if qp.A.size else np.zeros(0, dtype=bool)
    parts = [(eye, qp.lb), (-eye, -qp.ub)]
    if qp.A.size:
        parts += [(qp.A[~eq], qp.lower[~eq]), (-qp.A[~eq], -qp.upper[~eq])]
    g = np.vstack([p[0] for p in parts])
    h = np.concatenate([p[1] for p in parts])
    finite = np.isfinite(h)
    g, h = g[finite], h[finite]
    ae, be = (qp.A[eq], qp.lower[eq]) if eq.any() else (np.zeros((0, n)), np.zeros(0))
    norm = np.maximum(np.linalg.norm(g, axis=1), 1e-300)
    work = (g @ x - h) / norm <= POLISH_ACTIVE
    for _ in range(POLISH_ROUNDS):
        ga = np.vstack([g[work], ae])
        m = ga.shape[0]
        kkt = np.block([[qp.H, -ga.T], [ga, np.zeros((m, m))]])
        try:
            sol = np.linalg.solve(kkt, np.concatenate([-qp.f, h[work], be]))
        except np.linalg.LinAlgError:  # dependent rows in the set (a bound and a row saying the same)
            return None
        xp, lam = sol[:n], sol[n:n + int(work.sum())]
        slack = (g @ xp - h) / norm
        slack[work] = 0.0
        if slack.min() < -POLISH_FEASIBLE:
            work[int(np.argmin(slack))] = True
            continue
        if lam.size and lam.min() < -POLISH_STATIONARY:
            work[np.flatnonzero(work)[int(np.argmin(lam))]] = False
            continue
        if ae.shape[0] and np.abs(ae @ xp - be).max() > POLISH_FEASIBLE:
            return None
        return xp
    return None


def _unit_rows(con: dict, y0: np.ndarray) -> dict:
    """The constraint with each row divided by the norm of its gradient at y0 (the same feasible
    set; rows of one scale for SLSQP's merit function)."""
    fun, jac = con["fun"], con["jac"]
    norm = np.linalg.norm(np.atleast_2d(jac(y0)), axis=1)
    inv = 1.0 / np.where(norm > 1e-12, norm, 1.0)
    return {"type": con["type"], "fun": lambda y: fun(y) * inv, "jac": lambda y: np.atleast_2d(jac(y)) * inv[:, None]}


def _whitening(hess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """T with T^T H T = I on the variables H couples (``mixed``: a non-zero off the diagonal in
    their row), T = D L^-T there with D = diag(H)^-1/2 and L L^T = D H D (Cholesky), and
    T = diag(H)^-1/2 on the others (diagonal: they keep box bounds). Falls back to the diagonal
    scaling alone when that block is not positive definite."""
    n = hess.shape[0]
    d = 1.0 / np.sqrt(np.maximum(np.abs(np.diag(hess)), 1e-12))
    t = np.diag(d)
    off = hess - np.diag(np.diag(hess))
    mixed = np.any(off != 0.0, axis=1)
    idx = np.flatnonzero(mixed)
    if idx.size:
        block = hess[np.ix_(idx, idx)] * np.outer(d[idx], d[idx])
        try:
            lower = np.linalg.cholesky(0.5 * (block + block.T))
        except np.linalg.LinAlgError:
            return t, np.zeros(n, dtype=bool)
        t[np.ix_(idx, idx)] = d[idx, None] * np.linalg.inv(lower).T
    return t, mixed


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
