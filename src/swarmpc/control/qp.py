"""Quadratic programs and the solvers behind the MPCs.

One problem type, :class:`QuadraticProgram`,

    minimise   0.5 x^T H x + f^T x
    subject to lb <= x <= ub                       (simple bounds)
               lower <= A x <= upper               (rows; equality where lower == upper and eq)

and interchangeable back ends: DAQP (default, a dual active-set solver in C) and SciPy's
SLSQP (the paper's SQP family). quadprog is used as an independent reference in the tests.
"""

from __future__ import annotations

import ctypes
import time
from contextlib import contextmanager
from dataclasses import dataclass
from enum import Enum
from typing import Callable, Iterator

import daqp
import numpy as np
from scipy.optimize import minimize

_DAQP_EQ = 5  # DAQP "sense" flag for an equality row

#: Default of :class:`DAQPSolver`'s ``warm_start`` (off: results identical to cold solves).
DAQP_WARM_START = False

#: OpenBLAS threads while SciPy's SLSQP runs (None: leave OpenBLAS's own setting). SLSQP calls BLAS
#: on small matrices, and OpenBLAS's default of a thread per core spin-waits for a core another
#: process holds (10-16x slower when the other core is busy, no faster when idle); one thread
#: gives the same numbers (the matrices are below OpenBLAS's threading thresholds).
SLSQP_BLAS_THREADS: int | None = 1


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
    """DAQP back end: dense, warm-startable, exact active set; tolerances tightened.

    ``backend``: "c" calls DAQP's C entry point ``daqp_quadprog`` directly from compiled code
    (:mod:`._daqp_c`-style binding below: preallocated buffers, no Python objects per call);
    "python" goes through ``daqp.solve`` (the package's Cython binding); "auto" (default) takes
    "c" when the installed DAQP passed the layout self-check (:func:`daqp_c_available`). Both
    call the same C function with the same data and settings, so their results are identical.

    ``warm_start`` (default :data:`DAQP_WARM_START`, off): start each solve from the active set
    of the solver's previous optimal solve of the same size (n, m) (rows are assumed to keep
    their meaning between consecutive MPC steps; when they do not, DAQP only needs more
    iterations). Same optimum up to rounding (~1e-14 on Case 1), no longer bit-identical to a
    cold start, so off by default: docs/speed_notes.md has the measurements.

    After each solve, ``last_c_time`` holds DAQP's own setup + solve time (s) of that call,
    measured inside the C library (it is built with PROFILING).
    """

    name = "daqp"

    def __init__(self, primal_tol: float = 1e-9, backend: str = "auto", warm_start: bool | None = None) -> None:
        self.settings = {"primal_tol": primal_tol, "eps_prox": 0.0, "iter_limit": 2000}
        if backend == "auto":
            backend = "c" if daqp_c_available() else "python"
        elif backend == "c" and not daqp_c_available():
            raise RuntimeError(f"DAQP's C API is not usable here: {_DAQP_C_REASON}")
        elif backend not in ("c", "python"):
            raise ValueError(f"unknown DAQP backend {backend!r}; expected 'auto', 'c' or 'python'")
        self.backend = backend
        self.last_c_time = 0.0
        self.warm_start = (DAQP_WARM_START and backend == "c") if warm_start is None else warm_start
        if self.warm_start and backend != "c":
            raise ValueError("warm_start needs the C backend")
        self._c = _DaqpCall(self.settings, self.warm_start) if backend == "c" else None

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


def _status_of(flag: int, finite: bool) -> QPStatus:
    """QPStatus of a DAQP exit flag (1, 2: optimal, soft optimal; -1: infeasible; else failed)."""
    if flag == 1 or flag == 2:
        return QPStatus.OPTIMAL if finite else QPStatus.FAILED
    if flag == -1:
        return QPStatus.INFEASIBLE
    return QPStatus.FAILED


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
    with blas_threads(SLSQP_BLAS_THREADS):
        res = minimize(
            lambda y: 0.5 * y @ H @ y + f @ y, x0 / d, jac=lambda y: H @ y + f, method="SLSQP",
            bounds=list(zip(qp.lb / d, qp.ub / d)), constraints=scaled,
            options={"ftol": tol, "maxiter": maxiter},
        )
    res.x = d * res.x
    return res


# -- OpenBLAS threads ---------------------------------------------------------------------------
_OPENBLAS: list[tuple[str, Callable, Callable]] | None = None


def _openblas_libraries() -> list[tuple[str, Callable, Callable]]:
    """(path, get_num_threads, set_num_threads) of every OpenBLAS loaded in this process (NumPy's
    and SciPy's), found once through /proc/self/maps and called through ctypes (what threadpoolctl
    does; it is not a dependency here). Empty where that is not available."""
    global _OPENBLAS
    if _OPENBLAS is not None:
        return _OPENBLAS
    import scipy.linalg  # noqa: F401  (loads SciPy's OpenBLAS, so that it is found too)

    found: list[tuple[str, Callable, Callable]] = []
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            paths = sorted({ln.split()[-1] for ln in fh if "openblas" in ln.lower() and ln.split()[-1].startswith("/")})
    except OSError:
        paths = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in ("scipy_openblas", "openblas"):
            for suffix in ("", "64_"):
                get = getattr(lib, f"{name}_get_num_threads{suffix}", None)
                put = getattr(lib, f"{name}_set_num_threads{suffix}", None)
                if get is not None and put is not None:
                    found.append((path, get, put))
                    break
            else:
                continue
            break
    _OPENBLAS = found
    return found


@contextmanager
def blas_threads(n: int | None) -> Iterator[dict[str, int]]:
    """Limit every OpenBLAS loaded in this process to ``n`` threads (None: no change), restoring
    the previous counts after; yields {library: previous count}."""
    found = [] if n is None else _openblas_libraries()
    previous = {path: int(get()) for path, get, _ in found}
    try:
        for path, _, put in found:
            if previous[path] != n:
                put(n)
        yield previous
    finally:
        for path, _, put in found:
            if previous[path] != n:
                put(previous[path])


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


# -- DAQP's C API, called from compiled code ---------------------------------------------------
# The installed daqp wheel (a Cython extension) exports the C library's symbols. Calling
# daqp_quadprog directly skips the binding's per-call work (argument parsing, memoryviews,
# result dict) and ours (concatenating bounds, building sense); the data and settings passed are
# exactly those daqp.solve passes, so the results are identical (tests/test_speed_daqp.py).
# Struct layouts: DAQP 0.11's include/types.h (DAQPProblem, DAQPSettings) and api.h (DAQPResult);
# ctypes lays them out as the C compiler does, and _check_daqp_c() verifies the settings layout
# against daqp_default_settings and one solve against daqp.solve before the C path is used.


class _Problem(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("m", ctypes.c_int), ("ms", ctypes.c_int),
                ("H", ctypes.c_void_p), ("f", ctypes.c_void_p), ("A", ctypes.c_void_p),
                ("bupper", ctypes.c_void_p), ("blower", ctypes.c_void_p), ("sense", ctypes.c_void_p),
                ("break_points", ctypes.c_void_p), ("nh", ctypes.c_int), ("problem_type", ctypes.c_int)]


class _Settings(ctypes.Structure):
    _fields_ = [("primal_tol", ctypes.c_double), ("dual_tol", ctypes.c_double), ("zero_tol", ctypes.c_double),
                ("pivot_tol", ctypes.c_double), ("progress_tol", ctypes.c_double),
                ("cycle_tol", ctypes.c_int), ("iter_limit", ctypes.c_int), ("fval_bound", ctypes.c_double),
                ("eps_prox", ctypes.c_double), ("eta_prox", ctypes.c_double), ("rho_soft", ctypes.c_double),
                ("rel_subopt", ctypes.c_double), ("abs_subopt", ctypes.c_double), ("sing_tol", ctypes.c_double),
                ("refactor_tol", ctypes.c_double), ("time_limit", ctypes.c_double), ("w_soft", ctypes.c_double),
                ("eq_reduction", ctypes.c_int), ("presolve", ctypes.c_int)]


class _Result(ctypes.Structure):
    _fields_ = [("x", ctypes.c_void_p), ("lam", ctypes.c_void_p), ("fval", ctypes.c_double),
                ("soft_slack", ctypes.c_double), ("exitflag", ctypes.c_int), ("iter", ctypes.c_int),
                ("nodes", ctypes.c_int), ("solve_time", ctypes.c_double), ("setup_time", ctypes.c_double)]


# word (8-byte) indices of the fields the kernel writes or reads
_P_NM, _P_MS = _Problem.n.offset // 8, _Problem.ms.offset // 8
_P_H, _P_F, _P_A = _Problem.H.offset // 8, _Problem.f.offset // 8, _Problem.A.offset // 8
_P_BU, _P_BL, _P_SENSE = _Problem.bupper.offset // 8, _Problem.blower.offset // 8, _Problem.sense.offset // 8
_R_X, _R_LAM, _R_FVAL = _Result.x.offset // 8, _Result.lam.offset // 8, _Result.fval.offset // 8
_R_FLAG_ITER = _Result.exitflag.offset // 8  # exitflag (low half) and iter (high half) share a word
_R_SOLVE, _R_SETUP = _Result.solve_time.offset // 8, _Result.setup_time.offset // 8
_DAQP_C_REASON = "not checked yet"
_DAQP_C_OK: bool | None = None


def _load_daqp_c():
    """(daqp_default_settings, daqp_quadprog address) from the loaded daqp extension, or raise."""
    from importlib.metadata import version

    ver = version("daqp")
    if not ver.startswith("0.11."):
        raise RuntimeError(f"daqp {ver}: struct layouts verified for 0.11 only")
    lib = ctypes.CDLL(daqp.__file__)
    defaults = lib.daqp_default_settings
    defaults.argtypes, defaults.restype = [ctypes.c_void_p], None
    return defaults, ctypes.cast(lib.daqp_quadprog, ctypes.c_void_p).value


try:  # the kernel finds daqp_quadprog by name; the address is registered in every process
    import llvmlite.binding as _llvm
    from numba import njit, types as _nb_types

    _defaults_fn, _quadprog_addr = _load_daqp_c()
    _llvm.add_symbol("daqp_quadprog", _quadprog_addr)
    _c_quadprog = _nb_types.ExternalFunction(
        "daqp_quadprog", _nb_types.void(_nb_types.voidptr, _nb_types.voidptr, _nb_types.voidptr))
except Exception as exc:  # no numba, another daqp: the Python binding is used
    _DAQP_C_OK, _DAQP_C_REASON = False, f"{type(exc).__name__}: {exc}"
    njit = None

if njit is not None:

    @njit(cache=True)
    def _daqp_kernel(H, f, A, lb, ub, lower, upper, eq, settings, prob, res, res_f, bu, bl, sense, x, lam, warm):
        """Fill the bound and sense buffers, point the problem at the data, call daqp_quadprog.

        ``warm``: lam holds the multipliers of a previous solve of the same size, to start from
        its active set (DAQP's sense flags: 1 active, 2 lower). Returns (exit flag, iterations,
        fval, setup + solve time in C, x all finite)."""
        n, ma = f.shape[0], A.shape[0]
        m = n + ma
        for i in range(n):
            bu[i] = ub[i]
            bl[i] = lb[i]
            sense[i] = 0
        for i in range(ma):
            bu[n + i] = upper[i]
            bl[n + i] = lower[i]
            sense[n + i] = 5 if eq[i] else 0  # DAQP's equality flag
        if warm:
            for i in range(m):
                if sense[i] == 0:
                    if lam[i] > 0.0:
                        sense[i] = 1  # upper bound active
                    elif lam[i] < 0.0:
                        sense[i] = 3  # lower bound active
        prob[_P_NM] = n | (m << 32)  # int n, int m
        prob[_P_MS] = n  # int ms (simple bounds first); the upper half is padding
        prob[_P_H] = H.ctypes.data
        prob[_P_F] = f.ctypes.data
        prob[_P_A] = A.ctypes.data if ma > 0 else 0
        prob[_P_BU] = bu.ctypes.data
        prob[_P_BL] = bl.ctypes.data
        prob[_P_SENSE] = sense.ctypes.data
        for i in range(n):
            x[i] = np.nan  # untouched when the set-up fails
        for i in range(res.shape[0]):
            res[i] = 0  # as the Cython binding: a zeroed result each call
        res[_R_X] = x.ctypes.data
        res[_R_LAM] = lam.ctypes.data
        _c_quadprog(res.ctypes, prob.ctypes, settings.ctypes)
        word = res[_R_FLAG_ITER]
        flag = word & 0xFFFFFFFF
        if flag >= 0x80000000:
            flag -= 0x100000000
        finite = True
        for i in range(n):
            if not np.isfinite(x[i]):
                finite = False
        return flag, word >> 32, res_f[_R_FVAL], res_f[_R_SETUP] + res_f[_R_SOLVE], finite


class _DaqpCall:
    """Preallocated C structs and buffers of one solver (grown when a larger QP comes)."""

    def __init__(self, settings: dict, warm_start: bool = False) -> None:
        self.warm_start = warm_start
        self._warm: dict[int, tuple[int, np.ndarray]] = {}  # n -> (m, multipliers) of the last optimal solve
        self._settings = _Settings()
        _defaults_fn(ctypes.addressof(self._settings))
        for key, value in settings.items():
            setattr(self._settings, key, value)
        self._prob, self._res = _Problem(), _Result()
        self._settings_a = np.frombuffer(self._settings, dtype=np.uint8)
        self._prob_a = np.frombuffer(self._prob, dtype=np.int64)
        self._res_a = np.frombuffer(self._res, dtype=np.int64)
        self._res_f = np.frombuffer(self._res, dtype=np.float64)
        self._grow(16, 16)

    def _grow(self, n: int, m: int) -> None:
        self._x = np.empty(n)
        self._bu, self._bl, self._lam = np.empty(m), np.empty(m), np.empty(m)
        self._sense = np.zeros(m, dtype=np.int32)

    def solve(self, owner: DAQPSolver, qp: QuadraticProgram) -> QPSolution:
        H, f, A = qp.H, qp.f, qp.A
        if not (H.flags.c_contiguous and f.flags.c_contiguous and A.flags.c_contiguous
                and H.dtype == _F64 and f.dtype == _F64 and A.dtype == _F64):
            H, f, A = (np.ascontiguousarray(v, dtype=np.float64) for v in (H, f, A))
        n, m = f.shape[0], f.shape[0] + A.shape[0]
        if n > self._x.shape[0] or m > self._bu.shape[0]:
            self._grow(max(n, 2 * self._x.shape[0]), max(m, 2 * self._bu.shape[0]))
        x, lam, warm = self._x, self._lam, False
        if self.warm_start:
            last = self._warm.get(n)
            if last is not None and last[0] == m:
                lam[:m] = last[1]
                warm = True
        t0 = time.perf_counter()
        flag, iters, fval, c_time, finite = _daqp_kernel(
            H, f, A, qp.lb, qp.ub, qp.lower, qp.upper, qp.eq, self._settings_a, self._prob_a, self._res_a,
            self._res_f, self._bu, self._bl, self._sense, x, lam, warm)
        elapsed = time.perf_counter() - t0
        owner.last_c_time = c_time
        if self.warm_start:
            if flag > 0:
                self._warm[n] = (m, lam[:m].copy())
            else:
                self._warm.pop(n, None)
        return QPSolution(x[:n].copy(), _status_of(flag, finite), fval, elapsed, iters)


_F64 = np.dtype(np.float64)


def daqp_c_available() -> bool:
    """Whether DAQP's C API can be called directly (checked once per process, see _check_daqp_c)."""
    global _DAQP_C_OK, _DAQP_C_REASON
    if _DAQP_C_OK is None:
        try:
            _DAQP_C_REASON = _check_daqp_c()
        except Exception as exc:  # pragma: no cover - depends on the installed daqp
            _DAQP_C_REASON = f"{type(exc).__name__}: {exc}"
        _DAQP_C_OK = _DAQP_C_REASON == "ok"
    return _DAQP_C_OK


def _check_daqp_c() -> str:
    """Verify the layout before trusting it: daqp_default_settings writes exactly
    sizeof(DAQPSettings) bytes with DAQP 0.11's defaults, and a small QP with bounds, an
    inequality and an equality row gives daqp.solve's x, fval, exit flag and iterations."""
    size = ctypes.sizeof(_Settings)
    if (size, ctypes.sizeof(_Problem), ctypes.sizeof(_Result)) != (136, 80, 64):
        return f"unexpected struct sizes {size}, {ctypes.sizeof(_Problem)}, {ctypes.sizeof(_Result)}"
    probe = (ctypes.c_uint8 * (size + 64))(*([0xA5] * (size + 64)))
    _defaults_fn(ctypes.addressof(probe))
    raw = bytes(probe)
    if raw[size:] != bytes([0xA5]) * 64:
        return "daqp_default_settings writes past sizeof(DAQPSettings)"
    got = _Settings.from_buffer_copy(raw[:size])
    expected = {"primal_tol": 1e-6, "dual_tol": 1e-12, "zero_tol": 1e-11, "pivot_tol": 1e-8,
                "progress_tol": 1e-14, "cycle_tol": 10, "iter_limit": 10000, "fval_bound": 1e30,
                "eps_prox": -1e-6, "eta_prox": -1.0, "rho_soft": 1e-6, "sing_tol": 3.7e-11,
                "refactor_tol": 1e-9, "w_soft": 0.0, "eq_reduction": 0, "presolve": 1}
    bad = [k for k, v in expected.items() if getattr(got, k) != v]
    if bad:
        return f"default settings differ from DAQP 0.11's in {bad}"
    H = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 2.0]])
    qp = QuadraticProgram(H, np.array([-1.0, 2.0, -3.0]), np.full(3, -0.8), np.full(3, 0.8),
                          np.array([[1.0, 1.0, 1.0], [1.0, -1.0, 0.0]]), np.array([0.3, 0.1]),
                          np.array([np.inf, 0.1]), np.array([False, True]))
    ref = DAQPSolver(backend="python")
    want = ref.solve(qp)
    c = _DaqpCall(ref.settings).solve(DAQPSolver(backend="python"), qp)
    if not (np.array_equal(c.x, want.x) and c.objective == want.objective and c.status is want.status
            and c.iterations == want.iterations and want.status is QPStatus.OPTIMAL):
        return "a test QP through the C API differs from daqp.solve"
    return "ok"


def make_solver(kind: str) -> DAQPSolver | SLSQPSolver:
    """A QP back end by name: "daqp" or "slsqp"."""
    if kind == "daqp":
        return DAQPSolver()
    if kind == "slsqp":
        return SLSQPSolver()
    raise ValueError(f"unknown solver {kind!r}; expected 'daqp' or 'slsqp'")
