"""DAQP through its C API (``DAQPSolver(backend="c")``) against the package's Python binding
(``backend="python"``, i.e. ``daqp.solve``) and quadprog.

Both back ends hand the same data and settings to the same C function, ``daqp_quadprog``, so
solutions, objective values, exit flags and iteration counts must be identical, bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from solvers import RecordingSolver, assert_same_solution, solve_with_quadprog
from test_qp_agreement import random_altitude_like_qp, random_planar_like_qp

import swarmpc
from swarmpc.bench import truncated
from swarmpc.kernels import daqp_c
from swarmpc.control import qp as qp_module
from swarmpc.control.qp import DAQPSolver, QPStatus, QuadraticProgram
from swarmpc.scenario import load_scenario

pytestmark = pytest.mark.skipif(not qp_module.daqp_c_available(), reason=daqp_c.reason())


def assert_identical(qp: QuadraticProgram, c: DAQPSolver, py: DAQPSolver):
    a, b = c.solve(qp), py.solve(qp)
    assert a.status is b.status
    assert a.iterations == b.iterations
    if b.status is QPStatus.OPTIMAL:
        assert np.array_equal(a.x, b.x)
        assert a.objective == b.objective
    return a


def copies(qp: QuadraticProgram) -> dict:
    return {name: getattr(qp, name).copy() for name in ("H", "f", "lb", "ub", "A", "lower", "upper", "eq")}


def test_auto_backend_is_the_c_api_here():
    assert DAQPSolver().backend == "c"
    assert daqp_c.reason() == "ok"
    with pytest.raises(ValueError):
        DAQPSolver(backend="fortran")


def test_identical_to_daqp_solve_on_random_planar_and_altitude_like_qps():
    rng = np.random.default_rng(11)
    c, py = DAQPSolver(backend="c", warm_start=False), DAQPSolver(backend="python")
    statuses = set()
    for i in range(150):
        qp = random_planar_like_qp(rng) if i % 2 else random_altitude_like_qp(rng)
        before = copies(qp)
        sol = assert_identical(qp, c, py)
        statuses.add(sol.status)
        for name, value in before.items():  # the C path reads its inputs, never writes them
            assert np.array_equal(getattr(qp, name), value), name
        if sol.status is QPStatus.OPTIMAL:
            ref = solve_with_quadprog(qp)
            assert_same_solution(qp, sol.x, ref)
        assert c.last_c_time > 0
    assert statuses == {QPStatus.OPTIMAL, QPStatus.INFEASIBLE}  # both branches exercised


def test_shapes_layouts_and_growing_buffers():
    rng = np.random.default_rng(12)
    c, py = DAQPSolver(backend="c", warm_start=False), DAQPSolver(backend="python")
    for n, m in ((1, 0), (2, 0), (3, 1), (30, 5), (40, 700), (5, 3)):  # growth past the initial 16/16
        L = rng.normal(size=(n, n))
        H = L @ L.T + 0.5 * np.eye(n)
        A = rng.normal(size=(m, n))
        lower = A @ rng.uniform(-0.1, 0.1, n) - 0.1
        qp = QuadraticProgram(H, rng.normal(size=n), np.full(n, -1.0), np.full(n, 1.0), A, lower,
                              np.full(m, np.inf), np.zeros(m, dtype=bool))
        sol = assert_identical(qp, c, py)
        assert sol.status is QPStatus.OPTIMAL and sol.x.shape == (n,)
        # Fortran-ordered and integer-free views are copied to C order, not misread
        qf = QuadraticProgram(np.asfortranarray(H), qp.f, qp.lb, qp.ub, np.asfortranarray(A), qp.lower,
                              qp.upper, qp.eq)
        assert np.array_equal(c.solve(qf).x, sol.x)
    # solutions are fresh arrays, not views of the solver's buffers
    first = c.solve(qp).x
    keep = first.copy()
    c.solve(QuadraticProgram(2 * H, -qp.f, qp.lb, qp.ub, A, lower, qp.upper, qp.eq))
    assert np.array_equal(first, keep)


def test_infeasible_and_equality_rows():
    c, py = DAQPSolver(backend="c", warm_start=False), DAQPSolver(backend="python")
    bad = QuadraticProgram(np.eye(2), np.zeros(2), np.full(2, -1.0), np.full(2, 1.0),
                           np.array([[1.0, 1.0]]), np.array([5.0]), np.array([np.inf]), np.array([False]))
    assert assert_identical(bad, c, py).status is QPStatus.INFEASIBLE
    eq = QuadraticProgram(np.diag([1.0, 2.0, 3.0]), np.array([1.0, -1.0, 0.5]), np.full(3, -2.0), np.full(3, 2.0),
                          np.array([[1.0, 1.0, 1.0], [0.0, 1.0, -1.0]]), np.array([0.5, -np.inf]),
                          np.array([0.5, 0.2]), np.array([True, False]))
    sol = assert_identical(eq, c, py)
    assert sol.status is QPStatus.OPTIMAL
    assert sol.x.sum() == pytest.approx(0.5, abs=1e-12)


@pytest.mark.parametrize("name,formulation", [("case1", "safe"), ("case2", "safe"), ("case2", "paper")])
def test_identical_on_real_mpc_qps(name, formulation):
    """Every altitude and planar QP of the first 150 steps of a closed loop, solved both ways."""
    data = load_scenario(name).model_dump(mode="json")
    data.setdefault("avoidance", {})["formulation"] = formulation
    if name == "case2":  # obstacle next to the start: neighbour and obstacle rows early
        data["obstacles"] = [{"center": [3.6, 2.4, -1.0], "radius": 1.0}]
    sc = truncated(swarmpc.scenario.parse_scenario(data), 150)
    sim = swarmpc.Simulation(sc, integrator="rk4")
    assert all(a.planar.solver.backend == "c" for a in sim.agents)
    recorders = [RecordingSolver(a.planar.solver) for a in sim.agents]
    for agent, rec in zip(sim.agents, recorders):  # the generic path (build, then solve): every QP seen
        agent.altitude.solver = agent.planar.solver = rec
    while not sim.done:
        sim.step()
    seen = [qp for rec in recorders for qp, _ in rec.calls]
    c, py = DAQPSolver(backend="c", warm_start=False), DAQPSolver(backend="python")
    rows = max(qp.A.shape[0] for qp in seen)
    assert len(seen) >= 2 * 3 * 150 and rows > 40
    for qp in seen:
        assert_identical(qp, c, py)
    for qp in seen[::25]:
        sol = c.solve(qp)
        ref = solve_with_quadprog(qp)
        if sol.status is QPStatus.OPTIMAL and ref is not None:
            assert_same_solution(qp, sol.x, ref)


def test_warm_start_same_optimum_fewer_iterations():
    """Warm start (qp.DAQP_WARM_START, the default): the closed loop agrees with cold solves to
    rounding (they differ in the last bits)."""
    sc = truncated(load_scenario("case1"), 120)
    runs = {}
    saved = qp_module.DAQP_WARM_START
    try:
        for warm in (False, True):
            qp_module.DAQP_WARM_START = warm
            sim = swarmpc.Simulation(sc, integrator="rk4")
            assert all(a.planar.solver.warm_start is warm for a in sim.agents)
            while not sim.done:
                sim.step()
            res = sim.result()
            runs[warm] = res
    finally:
        qp_module.DAQP_WARM_START = saved
    cold, warm = runs[False], runs[True]
    np.testing.assert_allclose(warm.states, cold.states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(warm.plans, cold.plans, rtol=0, atol=1e-9)
    assert DAQPSolver().warm_start and not DAQPSolver(backend="python").warm_start  # the defaults
    with pytest.raises(ValueError):
        DAQPSolver(backend="python", warm_start=True)


def test_warm_start_iterations_on_a_qp_sequence():
    rng = np.random.default_rng(13)
    cold, warm = DAQPSolver(warm_start=False), DAQPSolver(warm_start=True)
    base = random_planar_like_qp(rng)
    its_cold = its_warm = 0
    for k in range(30):  # a slowly drifting QP: same rows, moving right-hand side
        qp = QuadraticProgram(base.H, base.f + 0.01 * k, base.lb, base.ub, base.A, base.lower + 0.002 * k,
                              base.upper, base.eq)
        a, b = cold.solve(qp), warm.solve(qp)
        assert a.status is b.status is QPStatus.OPTIMAL
        assert_same_solution(qp, b.x, a.x)
        its_cold += a.iterations
        its_warm += b.iterations
    assert its_warm < its_cold


def test_warm_start_by_row_keys_when_rows_come_and_go():
    """Rows left out and back (as the planar presolve does): the warm start carries the active set
    over by row key; the optimum is the cold one, and it takes fewer iterations than without keys."""
    rng = np.random.default_rng(21)
    base = random_planar_like_qp(rng)
    m = base.A.shape[0]
    cold, keyed, plain = DAQPSolver(warm_start=False), DAQPSolver(warm_start=True), DAQPSolver(warm_start=True)
    its = {"keyed": 0, "plain": 0}
    for k in range(40):
        keep = np.sort(rng.choice(m, size=m - int(rng.integers(1, 4)), replace=False))  # a few rows out
        f = base.f + 0.01 * k
        lower = base.lower + 0.002 * k
        qp = QuadraticProgram(base.H, f, base.lb, base.ub, base.A[keep], lower[keep], base.upper[keep],
                              base.eq[keep], keep, m)
        ref = cold.solve(qp)
        for name, solver in (("keyed", keyed), ("plain", plain)):
            use = qp if name == "keyed" else QuadraticProgram(*(getattr(qp, f) for f in
                                                                 ("H", "f", "lb", "ub", "A", "lower", "upper", "eq")))
            sol = solver.solve(use)
            assert sol.status is ref.status
            if ref.status is QPStatus.OPTIMAL:
                assert_same_solution(qp, sol.x, ref.x)
            its[name] += sol.iterations
    assert its["keyed"] < its["plain"], its
