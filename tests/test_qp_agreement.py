"""DAQP, swarmpc's QP solver, against quadprog (an independent active-set solver) and SLSQP: on
random QPs shaped like the MPCs' and on the x-y MPC's real problems with avoidance rows."""

from __future__ import annotations

import numpy as np
import pytest

import swarmpc
from swarmpc.control.qp import DAQPSolver, QPStatus, QuadraticProgram, SLSQPSolver, make_solver
from swarmpc.scenario import load_scenario, parse_scenario
from solvers import assert_same_solution, cost_matrices, record_planar, solve_with_quadprog, stacked

TS = 0.02  # s
G = 9.81  # m/s^2


# =============================================================================================
# QP back ends: DAQP against quadprog
# =============================================================================================
def random_planar_like_qp(rng) -> QuadraticProgram:
    hc, hp = int(rng.choice([3, 6])), 40
    n = 2 * hc + 2
    beta = -TS * rng.uniform(8, 12)
    H = np.zeros((n, n))
    f = np.zeros(n)
    u_prev = rng.uniform(-0.2, 0.2, 2)
    sens = []
    for a in range(2):
        P0, Sp, V0, Sv = stacked(TS, hp, hc, beta, 0.0, rng.normal(), rng.normal(), u_prev[a])
        ref = rng.normal(scale=2.0) + np.zeros(hp)
        Ha, fa = cost_matrices(P0, Sp, V0, Sv, ref, np.zeros(hp), 1.5, 0.5, 0.01)
        sl = slice(a * hc, (a + 1) * hc)
        H[sl, sl], f[sl] = Ha, fa
        sens.append((P0, Sp))
    w = 10.0 ** rng.uniform(3, 8)  # slack penalties over the range the planar MPC uses
    H[2 * hc, 2 * hc] = H[2 * hc + 1, 2 * hc + 1] = 2 * w
    f[2 * hc] = f[2 * hc + 1] = w
    lb = np.concatenate((np.full(2 * hc, -0.05), [0.0, 0.0]))
    ub = np.concatenate((np.full(2 * hc, 0.05), [1e3, 1e3]))
    cum = np.tril(np.ones((hc, hc)))
    rows = [np.hstack((cum, np.zeros((hc, hc + 2)))), np.hstack((np.zeros((hc, hc)), cum, np.zeros((hc, 2))))]
    lower = [np.full(hc, -0.2 - u_prev[0]), np.full(hc, -0.2 - u_prev[1])]
    upper = [np.full(hc, 0.2 - u_prev[0]), np.full(hc, 0.2 - u_prev[1])]
    m = int(rng.integers(5, 60))  # half-space rows n^T p(h) + s >= b, like the keep-outs
    for _ in range(m):
        h = int(rng.integers(1, hp))
        ang = rng.uniform(0, 2 * np.pi)
        nx, ny = np.cos(ang), np.sin(ang)
        row = np.zeros(n)
        row[:hc] = nx * beta * sens[0][1][h]
        row[hc : 2 * hc] = ny * beta * sens[1][1][h]
        row[2 * hc + int(rng.integers(0, 2))] = 1.0
        rows.append(row[None, :])
        lower.append(np.array([rng.normal(scale=0.3)]))
        upper.append(np.array([np.inf]))
    A = np.vstack(rows)
    return QuadraticProgram(H, f, lb, ub, A, np.concatenate(lower), np.concatenate(upper),
                            np.zeros(A.shape[0], dtype=bool))


def random_altitude_like_qp(rng) -> QuadraticProgram:
    hp, hc = 40, 3
    phi, theta = rng.uniform(-0.3, 0.3, 2)
    beta = -TS * np.cos(phi) * np.cos(theta)
    f_prev = rng.uniform(5, 15)
    z0 = rng.uniform(-3, 0)
    P0, Sp, V0, Sv = stacked(TS, hp, hc, beta, TS * G, z0, rng.normal(scale=0.3), f_prev)
    ref = np.full(hp, z0 + rng.choice([0.1, 0.5, 3.0]) * rng.normal())
    H, f = cost_matrices(P0, Sp, V0, Sv, ref, np.zeros(hp), 2.0, 0.05, 0.01)
    cum = np.tril(np.ones((hc, hc)))
    A = np.vstack((cum, Sp[-1], Sv[-1]))
    lower = np.concatenate((np.full(hc, -20 - f_prev), [ref[-1] - P0[-1], -V0[-1]]))
    upper = np.concatenate((np.full(hc, 20 - f_prev), [ref[-1] - P0[-1], -V0[-1]]))
    eq = np.array([False] * hc + [True, True])
    return QuadraticProgram(H, f, np.full(hc, -5.0), np.full(hc, 5.0), A, lower, upper, eq)


def test_daqp_agrees_with_quadprog_on_random_planar_like_qps():
    rng = np.random.default_rng(5)
    solver = DAQPSolver()
    for _ in range(60):
        qp = random_planar_like_qp(rng)
        sol = solver.solve(qp)
        assert sol.status is QPStatus.OPTIMAL
        ref = solve_with_quadprog(qp)
        hc = (qp.n - 2) // 2
        assert_same_solution(qp, sol.x, ref, first_moves=(0, hc))
        assert sol.objective == pytest.approx(qp.objective(sol.x), rel=1e-6, abs=1e-6)


def test_daqp_agrees_with_quadprog_on_altitude_like_qps_with_equalities():
    rng = np.random.default_rng(6)
    solver = DAQPSolver()
    n_feasible = n_infeasible = 0
    for _ in range(60):
        qp = random_altitude_like_qp(rng)
        sol = solver.solve(qp)
        ref = solve_with_quadprog(qp)
        if ref is None:
            n_infeasible += 1
            assert sol.status is not QPStatus.OPTIMAL
            continue
        n_feasible += 1
        assert sol.status is QPStatus.OPTIMAL
        assert_same_solution(qp, sol.x, ref, first_moves=(0,))
        np.testing.assert_allclose(qp.A[qp.eq] @ sol.x, qp.lower[qp.eq], atol=1e-7)
    assert n_feasible > 5 and n_infeasible > 5  # both branches exercised


def test_daqp_and_slsqp_agree_with_quadprog_on_small_dense_qps():
    rng = np.random.default_rng(7)
    for _ in range(20):
        n, m = 5, 4
        L = rng.normal(size=(n, n))
        H = L @ L.T + 0.1 * np.eye(n)
        f = rng.normal(size=n)
        A = rng.normal(size=(m, n))
        x_feas = rng.uniform(-0.5, 0.5, n)
        lower = A @ x_feas - rng.uniform(0, 0.5, m)
        upper = np.where(rng.random(m) < 0.5, A @ x_feas + rng.uniform(0, 0.5, m), np.inf)
        eq = np.zeros(m, dtype=bool)
        eq[0] = True
        lower[0] = upper[0] = A[0] @ x_feas
        qp = QuadraticProgram(H, f, np.full(n, -1.0), np.full(n, 1.0), A, lower, upper, eq)
        ref = solve_with_quadprog(qp)
        d = DAQPSolver().solve(qp)
        s = SLSQPSolver().solve(qp)
        assert d.status is QPStatus.OPTIMAL and s.status is QPStatus.OPTIMAL
        np.testing.assert_allclose(d.x, ref, atol=1e-7)  # strictly convex and small: whole vector
        np.testing.assert_allclose(s.x, ref, atol=1e-4)


def test_daqp_reports_infeasible():
    qp = QuadraticProgram(np.eye(2), np.zeros(2), np.full(2, -1.0), np.full(2, 1.0),
                          np.array([[1.0, 1.0]]), np.array([5.0]), np.array([np.inf]), np.array([False]))
    assert DAQPSolver().solve(qp).status is QPStatus.INFEASIBLE
    assert SLSQPSolver().solve(qp).status is not QPStatus.OPTIMAL
    assert qp.violation(np.array([1.0, 1.0])) == pytest.approx(3.0)
    assert qp.violation(np.array([2.0, 0.0])) == pytest.approx(3.0)  # bound by 1 and row by 3
    assert make_solver("daqp").name == "daqp"
    with pytest.raises(ValueError):
        make_solver("osqp")


@pytest.mark.parametrize("formulation", ["paper", "safe"])
def test_daqp_agrees_with_quadprog_on_real_planar_qps_with_avoidance_rows(formulation):
    """Case 2's swarm with the obstacle moved next to the start so that both neighbour (eq. 20) and
    obstacle (eq. 21) rows appear in the first second."""
    data = load_scenario("case2").model_dump(mode="json")
    data["duration"] = 1.0
    data["obstacles"] = [{"center": [3.6, 2.4, -1.0], "radius": 1.0}]
    data["avoidance"] = {"formulation": formulation}
    sc = parse_scenario(data)
    sim = swarmpc.Simulation(sc)
    recorders = record_planar(sim)
    result = sim.run()
    assert result.solver.obstacle_rows.max() > 0 and result.solver.agent_rows.max() > 0
    calls = [c for rec in recorders for c in rec.calls]
    hc = sc.planar_mpc.control_horizon
    checked = 0
    for qp, sol in calls[::4]:
        if qp.A.shape[0] <= 2 * hc:
            continue  # no avoidance rows in this one
        assert sol.status is QPStatus.OPTIMAL
        ref = solve_with_quadprog(qp)
        assert_same_solution(qp, sol.x, ref, first_moves=(0, hc))
        checked += 1
    assert checked >= 20


