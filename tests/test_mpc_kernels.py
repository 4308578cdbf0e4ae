"""The compiled MPC kernels give the same numbers as the straightforward NumPy code.

Each reference below is that NumPy code (kept here, verbatim where it matters), run on random
inputs. The free response is the same to the bit; the compiled cost and
altitude QP sum in another order than BLAS, so they agree to rounding (rtol 1e-12).
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc.control.altitude import AltitudeMPC, Fallback, MPCOutcome
from swarmpc.control.qp import DAQPSolver, QPSolution, QPStatus, QuadraticProgram
from swarmpc.kernels.tracking import axis_terms_into, cumulative_rows
from swarmpc.dynamics.prediction import CondensedAxis
from swarmpc.dynamics.vehicle import TABLE_I
from swarmpc.scenario.schema import AltitudeMPCConfig

TS = 0.02


def free_response_reference(axis: CondensedAxis, p0, v0, u_prev, beta, gamma=0.0, u_measured=None):
    ts = axis.ts
    u_meas = u_prev if u_measured is None else u_measured
    v = v0 + beta * (u_prev * axis._v_prev + u_meas * axis._v_meas) + gamma * axis._steps
    p = (p0 + ts * v0 * axis._steps + beta * (u_prev * axis._p_prev + u_meas * axis._p_meas)
         + ts * gamma * axis._gamma_p)
    return p, v


def axis_tracking_terms_reference(axis, beta, err_p, err_v, q_position, q_velocity, r):
    hess = (2.0 * beta * beta) * (q_position * axis.gram_p + q_velocity * axis.gram_v)
    hess[np.diag_indices_from(hess)] += 2.0 * r
    lin = (2.0 * beta) * (q_position * (axis.sp.T @ err_p) + q_velocity * (axis.sv.T @ err_v))
    return hess, lin


@pytest.mark.parametrize("lag", [0.0, 0.6])
def test_free_response_bit_identical_and_tracking_terms(lag):
    rng = np.random.default_rng(3)
    axis = CondensedAxis(TS, 40, 6 if lag else 3, lag)
    for _ in range(300):
        p0, v0, u, beta, gamma, um = rng.normal(size=6) * [3, 1, 0.2, 0.2, 0.2, 0.2]
        args = (np.float64(p0), v0, u, beta, gamma, um if lag else None)
        for got, want in zip(axis.free_response(*args), free_response_reference(axis, *args)):
            assert np.array_equal(got, want)
        err_p, err_v = rng.normal(size=(2, 40))
        strided = rng.normal(size=(40, 2))[:, 1]  # planar passes column slices
        for q in ((1.5, 0.5, 0.01), (2.0, 0.0, 0.0), (0.3, 0.05, 0.0)):
            for ep in (err_p, strided):
                hess, lin = np.zeros((axis.hc, axis.hc)), np.zeros(axis.hc)
                axis_terms_into(beta, axis.sp, axis.sv, axis.weighted_gram(q[0], q[1]), q[2], ep, err_v, *q[:2],
                                hess, lin, 0)
                want = axis_tracking_terms_reference(axis, beta, ep, err_v, *q)
                np.testing.assert_allclose(hess, want[0], rtol=1e-12, atol=1e-15)
                np.testing.assert_allclose(lin, want[1], rtol=1e-12, atol=1e-12 * np.abs(want[1]).max())
    assert not axis.weighted_gram(1.5, 0.5).flags.writeable  # shared: read-only


class AltitudeReference:
    """AltitudeMPC.update as it was (eqs. 8-10)."""

    def __init__(self, cfg, ts, vehicle, solver):
        self.cfg, self.ts, self.vehicle, self.solver = cfg, ts, vehicle, solver
        self.axis = CondensedAxis(ts, cfg.prediction_horizon, cfg.control_horizon)
        hc = cfg.control_horizon
        self._cum = cumulative_rows(hc)
        self._lb = np.full(hc, -cfg.delta_bound)
        self._ub = np.full(hc, cfg.delta_bound)

    def update(self, z, z_rate, phi, theta, thrust_prev, z_ref, z_rate_ref):
        cfg, veh, ts = self.cfg, self.vehicle, self.ts
        beta = -(ts / veh.mass) * np.cos(phi) * np.cos(theta)
        gamma = ts * veh.gravity
        p_free, v_free = free_response_reference(self.axis, z, z_rate, thrust_prev, beta, gamma)
        gain_p, gain_v = beta * self.axis.sp, beta * self.axis.sv
        err_p, err_v = p_free - z_ref, v_free - z_rate_ref
        hess, lin = axis_tracking_terms_reference(self.axis, beta, err_p, err_v, cfg.q_position, cfg.q_velocity, cfg.r)
        bound = cfg.thrust_bound
        rows = self._cum
        lower = np.full(rows.shape[0], cfg.thrust_lower - thrust_prev)
        upper = np.full(rows.shape[0], bound - thrust_prev)
        eq = np.zeros(rows.shape[0], dtype=bool)
        solutions: list[QPSolution] = []
        fallback = Fallback.NONE
        if cfg.terminal_constraints:
            term_rows = np.vstack((gain_p[-1], gain_v[-1]))
            term_rhs = np.array([-err_p[-1], -err_v[-1]])
            qp = QuadraticProgram(hess, lin, self._lb, self._ub, np.vstack((rows, term_rows)),
                                  np.concatenate((lower, term_rhs)), np.concatenate((upper, term_rhs)),
                                  np.concatenate((eq, [True, True])))
            solutions.append(self.solver.solve(qp))
            if solutions[-1].status is not QPStatus.OPTIMAL:
                fallback = Fallback.SOFT
                w = 2.0 * cfg.terminal_soft_weight
                hess = hess + w * (np.outer(gain_p[-1], gain_p[-1]) + np.outer(gain_v[-1], gain_v[-1]))
                lin = lin + w * (gain_p[-1] * err_p[-1] + gain_v[-1] * err_v[-1])
        if not solutions or fallback is Fallback.SOFT:
            qp = QuadraticProgram(hess, lin, self._lb, self._ub, rows, lower, upper, eq)
            solutions.append(self.solver.solve(qp))
        sol = solutions[-1]
        moves = sol.x
        if sol.status is not QPStatus.OPTIMAL:
            fallback, moves = Fallback.HOLD, np.zeros(cfg.control_horizon)
        positions = p_free + gain_p @ moves
        velocities = v_free + gain_v @ moves
        thrust = float(np.clip(thrust_prev + moves[0], cfg.thrust_lower, bound))
        return MPCOutcome(
            u=np.array([thrust]), moves=moves, positions=positions, velocities=velocities,
            status=solutions[0].status, fallback=fallback, solve_time=sum(s.solve_time for s in solutions),
            iterations=sum(s.iterations for s in solutions),
        )


@pytest.mark.parametrize("terminal", [True, False])
def test_altitude_update_matches_the_numpy_code(terminal):
    cfg = AltitudeMPCConfig(terminal_constraints=terminal)
    fast = AltitudeMPC(cfg, TS, TABLE_I, DAQPSolver(warm_start=False))
    ref = AltitudeReference(cfg, TS, TABLE_I, DAQPSolver(warm_start=False))
    rng = np.random.default_rng(4)
    hp = cfg.prediction_horizon
    fallbacks = set()
    for _ in range(400):
        z = rng.uniform(-3, 0)
        args = (np.float64(z), rng.normal(scale=0.5), *rng.uniform(-0.3, 0.3, 2), rng.uniform(5, 15),
                np.full(hp, z + rng.choice([0.05, 0.5, 3.0]) * rng.normal()), rng.normal(scale=0.2, size=hp))
        a, b = fast.update(*args), ref.update(*args)
        for name in ("u", "moves", "positions", "velocities"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-10, err_msg=name)
        assert (a.status, a.fallback) == (b.status, b.fallback)
        fallbacks.add(a.fallback)
    assert Fallback.NONE in fallbacks and (not terminal or Fallback.SOFT in fallbacks)


def test_blas_threads_limits_and_restores():
    from swarmpc.control import qp as qp_module

    from swarmpc.control import blas

    libs = blas._openblas_libraries()
    if not libs:
        pytest.skip("no OpenBLAS found in this process")
    before = {path: int(get()) for path, get, _ in libs}
    with qp_module.blas_threads(1) as previous:
        assert previous == before
        assert all(int(get()) == 1 for _, get, _ in libs)
    assert {path: int(get()) for path, get, _ in libs} == before
    with qp_module.blas_threads(None) as previous:  # no limit: untouched
        assert previous == {} and {path: int(get()) for path, get, _ in libs} == before
    assert qp_module.SLSQP_BLAS_THREADS == 1  # the slsqp mode's default
