"""Each MPC's QP built, solved by DAQP and turned into a plan inside the agent's compiled step
(:func:`~.cascade.cascade_step`), and the buffers the two MPCs keep for it.

The reference step (``control/reference_step.py``) builds the same problems with the same kernels
(:func:`~.planar_rows.planar_qp`, :func:`~.altitude_rows.altitude_qp`) and hands them to a solver
object; :func:`planar_step` and :func:`altitude_step` solve them with DAQP's C entry point
(:func:`~.daqp_c.warm_solve`) and compute the plan in the same call.
"""

from __future__ import annotations

import numpy as np
from . import jit

from . import daqp_c
from .prediction import axis_plan
from . import altitude_rows, planar_rows
from .altitude_rows import altitude_constants, altitude_qp, soften_terminal
from .planar_rows import planar_constants, planar_plan_into, planar_qp
from .qp_status import status_code


def usable(solver) -> bool:
    """Whether ``solver`` is DAQP through its C entry point (the only solver these kernels call)."""
    return getattr(solver, "c_call", None) is not None


class CompiledStepOwner:
    """Mixin of the MPCs: setting ``solver`` also sets ``_compiled``, the buffers of the MPC's part
    of the compiled agent step (``step_class``) when the solver is DAQP's C path, else None (the
    agent then takes the reference step: any solver, e.g. one that records its problems). Set
    ``solver`` last in ``__init__``: the buffers are sized from the MPC."""

    step_class: type

    @property
    def solver(self):
        return self._solver

    @solver.setter
    def solver(self, solver) -> None:
        self._solver = solver
        self._compiled = self.step_class(self) if usable(solver) else None


@jit
def _optimal(flag, finite):
    return status_code(flag, finite) == 0


@jit
def planar_step(args, gain, z_plan, ws, x_out, pos, vel, consts, scratch, rows, keys, eq):
    """:func:`~.planar_rows.planar_qp` (``args``: its per-step arguments, ``consts``: the MPC's
    constants, ``scratch`` and ``rows``: its outputs' buffers, :func:`~.planar_rows.scratch_views`
    and :func:`~.planar_rows.row_views`, with ``keys`` and ``eq`` the rows'), then
    :func:`~.daqp_c.warm_solve` on the rows it kept (``ws``: the solver's
    :meth:`~.daqp_c.DaqpCall.workspace`), then, when optimal, the plan into ``pos`` (Hp, 3) and
    ``vel`` (Hp, 2). The solution goes to ``x_out`` (n,). Returns (exit flag, iterations, time in
    DAQP's C code, x finite, 0); when ``rows`` has room for too few rows, nothing is solved and
    the last entry is the number of rows it needs."""
    c = planar_constants(*consts)
    sp, sv, lb, ub = c.sp, c.sv, c.lb, c.ub
    n = lb.shape[0]
    hess, lin, free_p, free_v = planar_rows.scratch_views(scratch, n, sp.shape[0])
    a, lower, upper = planar_rows.row_views(rows, n)
    m, n_keys = planar_qp(*args, consts, hess, lin, a, lower, upper, keys, free_p, free_v)
    if m < 0:  # a needs -m rows: the caller makes room and calls again
        return 0, 0, 0.0, False, -m
    flag, iters, fval, c_time, finite = daqp_c.warm_solve(hess, lin, a[:m], lb, ub, lower[:m], upper[:m], eq[:m],
                                                          keys[:m], n_keys, *ws)
    x = daqp_c.solution(ws)  # the solver's x buffer
    if _optimal(flag, finite):
        planar_plan_into(x, gain, sp, sv, free_p, free_v, z_plan, pos, vel)
    for i in range(x_out.shape[0]):
        x_out[i] = x[i]
    return flag, iters, c_time, finite, 0


@jit
def row_buffers(rows, n):
    """:func:`planar_step`'s ``rows``, ``keys`` and ``eq`` for ``rows`` rows of n columns."""
    return np.empty(rows * (n + 2)), np.empty(rows, np.int64), np.zeros(rows, np.bool_)


class PlanarStep:
    """:func:`planar_step` for one :class:`~.planar.PlanarMPC`, with its buffers (grown as the
    number of rows grows)."""

    def __init__(self, mpc) -> None:
        self.mpc = mpc
        self.call = mpc.solver.c_call
        n, hp = mpc.n, mpc.axis.hp
        self.scratch = np.empty(planar_rows.scratch_size(n, hp))  # planar_step's fixed-size outputs
        self.free_p, self.free_v = planar_rows.scratch_views(self.scratch, n, hp)[2:]
        self._fit(0)

    def _fit(self, rows: int) -> None:
        """Room for ``rows`` rows (those the presolve keeps, not all: far fewer in a large swarm)."""
        self.rows = max(rows, 64)
        mpc = self.mpc
        n = mpc.n
        self._fixed = (mpc._consts, self.scratch, *row_buffers(self.rows, n))  # planar_step's last

    def workspace(self, total: int) -> tuple:
        """DAQP's workspace for up to ``total`` rows before the presolve."""
        mpc = self.mpc
        return self.call.workspace(mpc.n, mpc.n + total, max(total, mpc.n_keys_by_source))


@jit
def altitude_step(args, consts, beta, scratch, ws, moves, pos, vel):
    """:meth:`~.altitude.AltitudeMPC.update`'s solves in one call: :func:`~.altitude_rows.altitude_qp`
    (``args``: its per-step arguments, ``consts``: the MPC's constants, ``scratch``: its outputs'
    buffer, :func:`~.altitude_rows.scratch_views`), the QP with the terminal
    rows (10g-h) when ``terminal``, and when that is not optimal (or without them) the QP without
    those rows, the terminal errors then penalised by ``soft_w`` (2 x terminal_soft_weight) when
    they were asked for. The last solve's x goes to ``moves`` (Hc,), or zeros when it is not
    optimal (the previous thrust held, as :meth:`~.altitude.AltitudeMPC.outcome` does), and the
    plan of ``moves`` to ``pos``/``vel`` (Hp,). Returns (exit flag, x finite) of the first and of
    the last solve, the number of solves, and the iterations and time in DAQP's C code over them."""
    c = altitude_constants(*consts)
    sp, sv, terminal = c.sp, c.sv, c.terminal
    lb, ub, eq_terminal, eq_rows = c.lb, c.ub, c.eq_terminal, c.eq_rows
    soft_w, no_keys = c.soft_w, np.zeros(0, np.int64)
    hp, hc = sp.shape
    hess, lin, a, lower, upper, p_free, v_free, err_end = altitude_rows.scratch_views(scratch, hc, hp)
    altitude_qp(*args, consts, hess, lin, a, lower, upper, p_free, v_free, err_end)
    flag0, finite0, iters, c_time, solves = 0, True, 0, 0.0, 0
    if terminal:
        flag0, iters, fval, c_time, finite0 = daqp_c.warm_solve(hess, lin, a, lb, ub, lower, upper, eq_terminal,
                                                                no_keys, -1, *ws)
        solves = 1
        if not _optimal(flag0, finite0):  # infeasible terminal rows: penalise the terminal errors instead
            soften_terminal(beta, sp, sv, err_end, soft_w, hess, lin)
    flag, finite = flag0, finite0
    if solves == 0 or not _optimal(flag0, finite0):
        flag, its, fval, c2, finite = daqp_c.warm_solve(hess, lin, a[:hc], lb, ub, lower[:hc], upper[:hc], eq_rows,
                                                        no_keys, -1, *ws)
        iters, c_time, solves = iters + its, c_time + c2, solves + 1
        if solves == 1:
            flag0, finite0 = flag, finite
    x = daqp_c.solution(ws)  # the solver's x buffer
    held = not _optimal(flag, finite)
    for i in range(hc):
        moves[i] = 0.0 if held else x[i]
    p, v = axis_plan(moves, beta, sp, sv, p_free, v_free)
    for i in range(hp):
        pos[i] = p[i]
        vel[i] = v[i]
    return flag0, finite0, flag, finite, solves, iters, c_time


class AltitudeStep:
    """:func:`altitude_step` for one :class:`~.altitude.AltitudeMPC`, with its buffers."""

    def __init__(self, mpc) -> None:
        self.mpc = mpc
        self.call = mpc.solver.c_call
        hc, hp = mpc.hc, mpc.axis.hp
        self.scratch = np.empty(altitude_rows.scratch_size(hc, hp))  # altitude_step's outputs

    def workspace(self) -> tuple:
        hc = self.mpc.hc
        return self.call.workspace(hc, 2 * hc + 2)
