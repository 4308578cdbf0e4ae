"""Solver objects the tests hand to the MPCs (each MPC's public ``solver``), an independent QP
solve (quadprog) and the condensed prediction model written out, to check the MPCs against."""

from __future__ import annotations

import numpy as np
import quadprog

from swarmpc.control.qp import DAQPSolver, QuadraticProgram


class ThroughSolver:
    """DAQP behind a plain solver object (``solve(qp)``): not DAQP's C entry point, so the agent
    takes the reference step (control/reference_step.py); counts its calls."""

    def __init__(self) -> None:
        self.inner = DAQPSolver()
        self.name, self.calls = self.inner.name, 0

    def solve(self, qp, x0=None):
        self.calls += 1
        return self.inner.solve(qp, x0)


def through_solver(agent) -> ThroughSolver:
    """Give both of ``agent``'s MPCs one :class:`ThroughSolver`; return it."""
    solver = ThroughSolver()
    agent.altitude.solver = agent.planar.solver = solver
    return solver


def solve_with_quadprog(qp: QuadraticProgram):
    """Returns x, or None when quadprog reports the constraints inconsistent.

    quadprog (Goldfarb-Idnani) breaks down on Hessians with condition numbers beyond ~1e9, which
    the heavily penalised slacks produce; it is therefore run on the Jacobi-scaled problem
    x = D y, D = diag(1 / sqrt(H_ii)) (an exact change of variables), and x is mapped back.
    """
    n = qp.n
    d = 1.0 / np.sqrt(np.diag(qp.H))
    H = d[:, None] * (0.5 * (qp.H + qp.H.T)) * d[None, :]
    f = d * qp.f
    A = qp.A * d[None, :]
    lb, ub = qp.lb / d, qp.ub / d
    cols, rhs = [], []
    eq_rows = qp.eq.astype(bool)
    for i in np.flatnonzero(eq_rows):
        cols.append(A[i])
        rhs.append(qp.lower[i])
    meq = len(cols)
    eye = np.eye(n)
    for j in range(n):
        if np.isfinite(lb[j]):
            cols.append(eye[j])
            rhs.append(lb[j])
        if np.isfinite(ub[j]):
            cols.append(-eye[j])
            rhs.append(-ub[j])
    for i in np.flatnonzero(~eq_rows):
        if np.isfinite(qp.lower[i]):
            cols.append(A[i])
            rhs.append(qp.lower[i])
        if np.isfinite(qp.upper[i]):
            cols.append(-A[i])
            rhs.append(-qp.upper[i])
    try:
        y = quadprog.solve_qp(H, -f, np.array(cols).T, np.array(rhs), meq)[0]
    except ValueError as exc:
        assert "inconsistent" in str(exc)
        return None
    return d * y


def assert_same_solution(qp, x_a, x_b, first_moves=(0,), obj_rtol=1e-7, move_atol=1e-5):
    obj_a, obj_b = qp.objective(x_a), qp.objective(x_b)
    scale = max(1.0, abs(obj_a), abs(obj_b), float(np.abs(qp.f).max(initial=0.0)) * 1e-3)
    assert abs(obj_a - obj_b) <= obj_rtol * scale, (obj_a, obj_b)
    for i in first_moves:
        assert abs(x_a[i] - x_b[i]) <= move_atol, (i, x_a[i], x_b[i])
    assert qp.violation(x_a) < 1e-6


class RecordingSolver:
    """Delegates to a real back end and keeps every QP and solution."""

    def __init__(self, inner):
        self.inner = inner
        self.name = inner.name
        self.calls: list[tuple[QuadraticProgram, object]] = []

    def solve(self, qp, x0=None):
        sol = self.inner.solve(qp, x0)
        self.calls.append((qp, sol))
        return sol


def record_planar(sim) -> list:
    """Give every agent's x-y MPC a :class:`RecordingSolver` (the reference step then runs); return them."""
    recorders = []
    for agent in sim.agents:
        rec = RecordingSolver(agent.planar.solver)
        agent.planar.solver = rec
        recorders.append(rec)
    return recorders


def stacked(ts: float, hp: int, hc: int, beta: float, gamma: float, p0: float, v0: float, u_prev: float):
    """Positions and velocities over h = 1..Hp as P = P0 + Sp ΔU, V = V0 + Sv ΔU, built by
    unrolling x_h = A^h x_0 + sum_{i<h} A^(h-1-i) (B u_i + G) with u = u_prev + M ΔU."""
    A = np.array([[1.0, ts], [0.0, 1.0]])
    B = np.array([0.0, beta])
    Gv = np.array([0.0, gamma])
    x0 = np.array([p0, v0])
    gam = np.zeros((hp, 2, hp))  # d x_h / d u_i
    free = np.zeros((hp, 2))
    for h in range(1, hp + 1):
        free[h - 1] = np.linalg.matrix_power(A, h) @ x0
        for i in range(h):
            Ap = np.linalg.matrix_power(A, h - 1 - i)
            gam[h - 1, :, i] = Ap @ B
            free[h - 1] += Ap @ Gv
    M = np.array([[1.0 if i >= j else 0.0 for j in range(hc)] for i in range(hp)])
    free = free + gam @ np.full(hp, u_prev)
    S_ = gam @ M  # (hp, 2, hc)
    return free[:, 0], S_[:, 0, :], free[:, 1], S_[:, 1, :]


def cost_matrices(P0, Sp, V0, Sv, p_ref, v_ref, q1, q2, r):
    """J = 0.5 x'Hx + f'x + c for the tracking cost (9)/(17), from scratch."""
    hc = Sp.shape[1]
    H = 2 * (q1 * Sp.T @ Sp + q2 * Sv.T @ Sv + r * np.eye(hc))
    f = 2 * (q1 * Sp.T @ (P0 - p_ref) + q2 * Sv.T @ (V0 - v_ref))
    return H, f
