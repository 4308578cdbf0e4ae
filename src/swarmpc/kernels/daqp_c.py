"""DAQP's C entry point ``daqp_quadprog`` called from compiled code (numba), with preallocated
structs and buffers: the same C function and data as ``daqp.solve``, without its per-call Python
work. Used by :class:`.qp.DAQPSolver` when :func:`daqp_c_available`."""

from __future__ import annotations

import ctypes
import time
from typing import TYPE_CHECKING

import daqp
import numpy as np

from . import jit

from ..control.qp_problem import QPSolution, QPStatus, QuadraticProgram, _status_of

if TYPE_CHECKING:
    from ..control.qp import DAQPSolver



# -- DAQP's C API, called from compiled code ---------------------------------------------------
# The installed daqp wheel (a Cython extension) exports the C library's symbols. Calling
# daqp_quadprog directly skips the binding's per-call work (argument parsing, memoryviews,
# result dict) and ours (concatenating bounds, building sense); the data and settings passed are
# exactly those daqp.solve passes, so the results are identical (tests/test_daqp_c_api.py).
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
    from numba import types as _nb_types

    _defaults_fn, _quadprog_addr = _load_daqp_c()
    _llvm.add_symbol("daqp_quadprog", _quadprog_addr)
    _c_quadprog = _nb_types.ExternalFunction(
        "daqp_quadprog", _nb_types.void(_nb_types.voidptr, _nb_types.voidptr, _nb_types.voidptr))
    _C_LOADED = True
except Exception as exc:  # no numba, another daqp: the Python binding is used
    _DAQP_C_OK, _DAQP_C_REASON = False, f"{type(exc).__name__}: {exc}"
    _C_LOADED = False

#: Indices in :meth:`DaqpCall.workspace`'s tuple: the solver's float buffers and sense flags
#: (:func:`buffers`), and the first of the warm-start slot's arrays (the part before it is the
#: same for every problem size).
WS_FLOATS, WS_SENSE, WS_SLOT = 3, 4, 6


if _C_LOADED:

    @jit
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

    @jit(inline="always")
    def buffers(floats, sense):
        """The solver's buffers from :meth:`DaqpCall.workspace`'s ``floats`` (bu, bl, lam of the
        bounds + rows capacity M = sense's size, then x): bu, bl, lam (M,), x."""
        cap = sense.shape[0]
        return floats[:cap], floats[cap:2 * cap], floats[2 * cap:3 * cap], floats[3 * cap:]

    @jit(inline="always")
    def slot_arrays(slot_f, slot_i):
        """A :class:`WarmSlot`'s arrays from its two buffers: lam (L,), keyed, prev (L,), info (4,)."""
        size = slot_i.shape[0] - 4
        return slot_f[:size], slot_f[size:], slot_i[:size], slot_i[size:]

    @jit
    def solution(ws):
        """The x buffer of a :meth:`DaqpCall.workspace` (the last solve's solution first)."""
        return buffers(ws[WS_FLOATS], ws[WS_SENSE])[3]

    @jit
    def warm_solve(H, f, A, lb, ub, lower, upper, eq, keys, n_keys, settings, prob, res, floats, sense, warm_on,
                   slot_f, slot_i):
        """:func:`_daqp_kernel` started from the active set of the slot's last optimal solve.

        The slot (one per problem size n, :class:`WarmSlot`, its arrays in ``slot_f`` and
        ``slot_i``: :func:`slot_arrays`) holds that solve's multipliers ``slot_lam`` (m,), the
        same by row key ``slot_keyed`` (n_keys,; zero but at that solve's keys, which
        ``slot_prev`` holds, so that only those are cleared: a key space can be large) and
        ``slot_info`` = [has a solve, its m, its n_keys or -1 without keys, how many keys
        ``slot_prev`` holds]. The simple bounds always mean the same; the
        rows are carried by key when both solves have keys over the same n_keys (``keys`` (m - n,),
        what each row stands for; an empty ``keys`` with n_keys = -1: none), else all of them when
        m is the same (taken to be the same rows), else none. ``floats``, ``sense``: the solver's
        buffers (:func:`buffers`). Returns what :func:`_daqp_kernel` does."""
        bu, bl, lam, x = buffers(floats, sense)
        slot_lam, slot_keyed, slot_prev, slot_info = slot_arrays(slot_f, slot_i)
        res_f = res.view(np.float64)
        n, m = f.shape[0], f.shape[0] + A.shape[0]
        warm = False
        if warm_on and slot_info[0] == 1:
            for i in range(n):
                lam[i] = slot_lam[i]
            if n_keys >= 0 and slot_info[2] == n_keys:
                for i in range(m - n):
                    lam[n + i] = slot_keyed[keys[i]]
            elif slot_info[1] == m:
                for i in range(n, m):
                    lam[i] = slot_lam[i]
            else:
                for i in range(n, m):
                    lam[i] = 0.0
            warm = True
        flag, iters, fval, c_time, finite = _daqp_kernel(H, f, A, lb, ub, lower, upper, eq, settings, prob, res,
                                                         res_f, bu, bl, sense, x, lam, warm)
        if warm_on:
            if flag > 0:
                for i in range(m):
                    slot_lam[i] = lam[i]
                slot_info[0], slot_info[1], slot_info[2] = 1, m, n_keys
                if n_keys >= 0:
                    for j in range(slot_info[3]):
                        slot_keyed[slot_prev[j]] = 0.0
                    for i in range(m - n):
                        slot_keyed[keys[i]] = lam[n + i]
                        slot_prev[i] = keys[i]
                    slot_info[3] = m - n
            else:
                slot_info[0] = 0
        return flag, iters, fval, c_time, finite


class WarmSlot:
    """What :func:`warm_solve` carries between the solves of one size n (grown, contents kept):
    lam (L,) and keyed (K,) end to end in ``f``, prev (L,) and info (4,) in ``i`` (two arrays
    for a compiled call instead of four), info = [has a solve, its m, its n_keys (-1: no keys),
    keys in prev]."""

    def __init__(self) -> None:
        self._set(np.zeros(16), np.zeros(16), np.zeros(16, dtype=np.int64), np.zeros(4, dtype=np.int64))

    def _set(self, lam, keyed, prev, info) -> None:
        self.f, self.i = np.concatenate((lam, keyed)), np.concatenate((prev, info))
        self.lam, self.keyed, self.prev, self.info = slot_arrays(self.f, self.i)

    def fit(self, m: int, n_keys: int) -> "WarmSlot":
        lam, keyed, prev, info = self.lam, self.keyed, self.prev, self.info
        if m > lam.shape[0]:
            grown = max(m, 2 * lam.shape[0])
            lam = np.concatenate((lam, np.zeros(grown - lam.shape[0])))
            prev = np.concatenate((prev, np.zeros(grown - prev.shape[0], dtype=np.int64)))
        if n_keys > keyed.shape[0]:  # grown with the multipliers by key kept, so the warm start goes on: how
            # large a workspace a caller asks for must not change a run
            keyed = np.concatenate((keyed, np.zeros(max(n_keys, 2 * keyed.shape[0]) - keyed.shape[0])))
        if lam is not self.lam or keyed is not self.keyed:
            self._set(lam, keyed, prev, info)
        return self


class DaqpCall:
    """Preallocated C structs and buffers of one solver (grown when a larger QP comes), and its
    warm-start slots, one per problem size n."""

    def __init__(self, settings: dict, warm_start: bool = False) -> None:
        self.warm_start = warm_start
        self.slots: dict[int, WarmSlot] = {}
        self._settings = _Settings()
        _defaults_fn(ctypes.addressof(self._settings))
        for key, value in settings.items():
            setattr(self._settings, key, value)
        self.generation = 0  # how many workspaces were made: a caller's copy of one is current while this stays
        self._prob, self._res = _Problem(), _Result()
        self._settings_a = np.frombuffer(self._settings, dtype=np.uint8)
        self._prob_a = np.frombuffer(self._prob, dtype=np.int64)
        self._res_a = np.frombuffer(self._res, dtype=np.int64)
        self._grow(16, 16)

    def _grow(self, n: int, m: int) -> None:
        self._workspaces: dict[int, tuple] = {}  # n -> (rows, keys it fits, workspace): made again after a growth
        self._floats = np.empty(3 * m + n)  # bu, bl, lam (m,), x (n,): buffers()
        self._sense = np.zeros(m, dtype=np.int32)
        self._bu, self._bl, self._lam, self._x = buffers(self._floats, self._sense)

    @property
    def last_setup_time(self) -> float:
        """DAQP's own set-up seconds in this solver's last solve (the QP made into the LDP it
        solves, and its buffers allocated: ``daqp_quadprog`` does it on every call), from the
        result struct the kernel fills; its solve time is ``last_c_time`` less this."""
        return float(self._res.setup_time)

    def workspace(self, n: int, m: int, n_keys: int = -1) -> tuple:
        """The arguments of :func:`warm_solve` after ``keys, n_keys``, for problems of up to n
        variables and m bounds + rows (and n_keys row keys): the structs, the buffers and the
        warm slot of size n."""
        hit = self._workspaces.get(n)
        if hit is not None and m <= hit[0] and n_keys <= hit[1]:
            return hit[2]
        if n > self._x.shape[0] or m > self._bu.shape[0]:
            self._grow(max(n, 2 * self._x.shape[0]), max(m, 2 * self._bu.shape[0]))
        slot = self.slots.get(n)
        if slot is None:
            slot = self.slots[n] = WarmSlot()
        slot.fit(m, n_keys)
        self.generation += 1
        ws = (self._settings_a, self._prob_a, self._res_a, self._floats, self._sense, self.warm_start, slot.f, slot.i)
        self._workspaces[n] = (min(self._bu.shape[0], slot.lam.shape[0]), slot.keyed.shape[0], ws)
        return ws

    def solve(self, owner: "DAQPSolver", qp: QuadraticProgram) -> QPSolution:
        H, f, A = qp.H, qp.f, qp.A
        if not (H.flags.c_contiguous and f.flags.c_contiguous and A.flags.c_contiguous
                and H.dtype == _F64 and f.dtype == _F64 and A.dtype == _F64):
            H, f, A = (np.ascontiguousarray(v, dtype=np.float64) for v in (H, f, A))
        n, m = f.shape[0], f.shape[0] + A.shape[0]
        keys = qp.row_keys
        n_keys = -1 if keys is None else qp.n_keys
        ws = self.workspace(n, m, n_keys)
        t0 = time.perf_counter()
        flag, iters, fval, c_time, finite = warm_solve(
            H, f, A, qp.lb, qp.ub, qp.lower, qp.upper, qp.eq, _NO_KEYS if keys is None else keys, n_keys, *ws)
        elapsed = time.perf_counter() - t0
        owner.last_c_time = c_time
        return QPSolution(self._x[:n].copy(), _status_of(flag, finite), fval, elapsed, iters)


_NO_KEYS = np.zeros(0, dtype=np.int64)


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
    from ..control.qp import DAQPSolver  # the Python binding is the reference

    ref = DAQPSolver(backend="python")
    want = ref.solve(qp)
    c = DaqpCall(ref.settings).solve(DAQPSolver(backend="python"), qp)
    if not (np.array_equal(c.x, want.x) and c.objective == want.objective and c.status is want.status
            and c.iterations == want.iterations and want.status is QPStatus.OPTIMAL):
        return "a test QP through the C API differs from daqp.solve"
    return "ok"


def reason() -> str:
    """Why the C path is (not) used: "ok", or what failed (after :func:`daqp_c_available`)."""
    daqp_c_available()
    return _DAQP_C_REASON
