"""The slsqp mode (``--solver slsqp``) against DAQP: on the safe formulation's convex x-y QP both
back ends must find the same optimum (the QP's solution is unique: its Hessian is positive
definite), with and without separating-plane rows, and the closed loop must fly the same."""

from __future__ import annotations

import numpy as np
import pytest
import quadprog

import swarmpc
from swarmpc.control.planar import PlanarMPC
from swarmpc.control.qp import DAQPSolver, QPStatus, SLSQPSolver
from swarmpc.coordination.constraints import HalfSpaces, KeepOuts, Kind
from swarmpc.dynamics import TABLE_I
from swarmpc.scenario import loads_scenario
from swarmpc.scenario.schema import AvoidanceConfig, PlanarMPCConfig

TS, HP = 0.02, 40


def problem(rng, planes: bool):
    """A planar MPC step: a reference 0.5 m away moving at up to 0.5 m/s, and (``planes``) a
    separating plane at every step h = 2..Hp that cuts the way there (so rows are active)."""
    pos = rng.uniform(-1, 1, 2)
    vel = rng.uniform(-0.5, 0.5, 2)
    t = TS * np.arange(1, HP + 1)
    ref_p = pos + rng.uniform(-0.5, 0.5, 2) + np.outer(t, rng.uniform(-0.5, 0.5, 2))
    ref_v = np.gradient(ref_p, TS, axis=0)
    z_plan = np.full(HP, -1.0)
    half = HalfSpaces.empty()
    if planes:
        away = pos - ref_p[-1]
        n = np.append(away / np.linalg.norm(away), 0.0)  # pointing back from the reference
        steps = np.arange(2, HP + 1)
        offset = np.full(steps.size, n[:2] @ pos - 0.05)  # 5 cm of room towards the reference
        half = HalfSpaces(steps, np.tile(n, (steps.size, 1)), offset, np.full(steps.size, int(Kind.AGENT)))
    around = np.column_stack((np.tile(pos, (HP, 1)), z_plan))
    return (pos, vel, rng.uniform(8, 12), rng.uniform(-0.05, 0.05, 2), ref_p, ref_v, z_plan, KeepOuts.empty(), half,
            around)


@pytest.mark.parametrize("planes", [False, True])
def test_slsqp_finds_daqps_optimum(planes):
    rng = np.random.default_rng(11)
    cfg, av = PlanarMPCConfig(), AvoidanceConfig()
    daqp_mpc = PlanarMPC(cfg, av, TS, TABLE_I, DAQPSolver())
    slsqp_mpc = PlanarMPC(cfg, av, TS, TABLE_I, SLSQPSolver())
    pressed = 0
    for _ in range(8):
        args = problem(rng, planes)
        a, b = daqp_mpc.update(*args), slsqp_mpc.update(*args)
        assert a.status is QPStatus.OPTIMAL and b.status is QPStatus.OPTIMAL
        np.testing.assert_allclose(b.u, a.u, atol=1e-6)
        np.testing.assert_allclose(b.moves, a.moves, atol=1e-6)
        np.testing.assert_allclose(b.positions, a.positions, atol=1e-6)
        if planes:
            half = args[8]
            room = half.normal[:, :2] @ np.zeros(2)  # rows: n . p(h) >= offset, p(h) = plan row h - 1
            margin = np.einsum("ij,ij->i", half.normal, b.positions[half.step - 1]) - half.offset
            assert margin.min() >= -1e-6 - b.slack + room.min() * 0
            pressed += int(np.abs(margin).min() < 1e-6)
    if planes:
        assert pressed >= 4  # the planes were active, not decoration


def test_slsqp_solver_matches_quadprog_on_the_assembled_qp():
    """The QP of an MPC step with planes, solved by SLSQPSolver and by quadprog (an independent
    dual active-set code): the same objective and first moves."""
    rng = np.random.default_rng(5)
    mpc = PlanarMPC(PlanarMPCConfig(), AvoidanceConfig(), TS, TABLE_I, DAQPSolver())
    for _ in range(4):
        pos, vel, f, u_prev, ref_p, ref_v, z_plan, _, half, around = problem(rng, True)
        qp, _, _ = mpc._assemble(half, -TS * f / TABLE_I.mass, 0.2, pos, vel, u_prev, u_prev, ref_p, ref_v, z_plan,
                                 np.ascontiguousarray(around))
        sol = SLSQPSolver().solve(qp)
        assert sol.status is QPStatus.OPTIMAL
        n = qp.n
        c = np.vstack([np.eye(n), -np.eye(n), qp.A, -qp.A[np.isfinite(qp.upper)]])
        b = np.concatenate([qp.lb, -qp.ub, qp.lower, -qp.upper[np.isfinite(qp.upper)]])
        keep = np.isfinite(b) & (np.abs(b) < 1e3)  # (the slacks' caps, 1e3, never bind)
        d = 1.0 / np.sqrt(np.diag(qp.H))  # quadprog in x = D z, D = diag(H)^-1/2 (its cond ~1e11 otherwise)
        z = quadprog.solve_qp(qp.H * np.outer(d, d), -qp.f * d, (c[keep] * d).T, b[keep])[0]
        x = d * z
        assert qp.objective(sol.x) == pytest.approx(qp.objective(x), rel=1e-8, abs=1e-8)
        hc = mpc.hc
        np.testing.assert_allclose(sol.x[[0, hc]], x[[0, hc]], atol=1e-6)


SINGLE = """name = "single"
duration = 2.0
[reference]
type = "line"
start = [1.0, 0.5, -1.0]
velocity = [0.2, 0.0, 0.0]
[[agents]]
start = [0.0, 0.0, -1.0]
[simulation]
integrator = "rk4"
"""


def test_slsqp_closed_loop_flies_as_daqp():
    """Two seconds of closed loop: every x-y solve optimal, and the flight the same as DAQP's to
    well under a millimetre (the optima agree to ~1e-8)."""
    sc = loads_scenario(SINGLE)
    daqp_run = swarmpc.Simulation(sc, solver="daqp").run()
    slsqp_run = swarmpc.Simulation(sc, solver="slsqp").run()
    assert (slsqp_run.solver.planar_status == 0).all() and (slsqp_run.solver.planar_fallback == 0).all()
    assert np.abs(slsqp_run.positions - daqp_run.positions).max() < 1e-4
    assert np.abs(slsqp_run.virtual - daqp_run.virtual).max() < 1e-4
    err = np.linalg.norm(slsqp_run.positions[-1] - slsqp_run.reference[-1])
    assert err < 0.6 * np.linalg.norm(slsqp_run.positions[0] - slsqp_run.reference[0])  # it got closer
