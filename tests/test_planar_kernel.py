"""The planar MPC's compiled QP (:func:`swarmpc.kernels.planar_rows.planar_qp`) equals the NumPy
code it replaced (kept here as references: the cost (17) per axis, the input rows, the half-space
and speed rows), to rounding: the compiled loops sum in another order than BLAS (rtol 1e-12)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc.control.planar import PlanarMPC
from swarmpc.control.qp import DAQPSolver, QPStatus, QuadraticProgram
from swarmpc.kernels.tracking import cumulative_rows
from swarmpc.coordination.constraints import HalfSpaces, Kind
from swarmpc.dynamics.vehicle import TABLE_I
from swarmpc.scenario import load_scenario


def halfspace_rows_reference(mpc: PlanarMPC, hs: HalfSpaces, gain, free_p, free_v, z_plan):
    """PlanarMPC._halfspace_rows as it was before the compiled kernel."""
    hc = mpc.hc
    rows = np.zeros((len(hs), mpc.n))
    h = hs.step - 1
    lead = hs.lead[:, None]
    sens = gain * (mpc.axis.sp[h] + lead * mpc.axis.sv[h])  # (m, Hc)
    rows[:, :hc] = hs.normal[:, :1] * sens
    rows[:, hc : 2 * hc] = hs.normal[:, 1:2] * sens
    rows[np.arange(len(hs)), mpc._slack_column(hs.step, hs.kind)] = mpc._slack_weight(hs.step, hs.kind)
    free = free_p[h] + lead * free_v[h]
    lower = hs.offset - hs.normal[:, 2] * z_plan[h] - np.einsum("ij,ij->i", hs.normal[:, :2], free)
    return rows, lower


def speed_rows_reference(mpc: PlanarMPC, gain: float, free_v: np.ndarray):
    """PlanarMPC._speed_rows as it was before the compiled kernel."""
    from swarmpc.control.planar import SPEED, SPEED_DIRECTIONS

    vmax = mpc.cfg.max_speed
    hc, hp = mpc.hc, free_v.shape[0]
    steps = np.unique([hc, hp]) - 1
    d = np.repeat(SPEED_DIRECTIONS, steps.size, axis=0)
    h = np.tile(steps, SPEED_DIRECTIONS.shape[0])
    sens = gain * mpc.axis.sv[h]
    rows = np.zeros((h.size, mpc.n))
    rows[:, :hc] = -d[:, :1] * sens
    rows[:, hc : 2 * hc] = -d[:, 1:2] * sens
    rows[:, 2 * hc + SPEED] = 1.0
    lower = -vmax * np.cos(np.pi / 8) + np.einsum("ij,ij->i", d, free_v[h])
    return rows, lower


def cost_reference(mpc: PlanarMPC, gain, free_p, free_v, ref_p, ref_v, previous):
    """The cost (17) per axis and term from the gains (tracking_terms), plus the slack penalties."""
    from swarmpc.control.planar import BRAKING_FACTOR, NEAR_FACTOR
    from swarmpc.kernels.tracking import tracking_terms

    def axis_tracking_terms(axis, beta, err_p, err_v, q1, q2, r):
        return tracking_terms(beta * axis.sp, beta * axis.sv, err_p, err_v, q1, q2, r)

    cfg, hc = mpc.cfg, mpc.hc
    hess, lin = np.zeros((mpc.n, mpc.n)), np.zeros(mpc.n)
    zeros = np.zeros(free_p.shape[0])
    for axis in range(2):
        sl = slice(axis * hc, (axis + 1) * hc)
        h_ax, f_ax = axis_tracking_terms(mpc.axis, gain, free_p[:, axis] - ref_p[:, axis],
                                         free_v[:, axis] - ref_v[:, axis], cfg.q_position, cfg.q_velocity, cfg.r)
        if cfg.plan_consistency > 0.0:
            h_c, f_c = axis_tracking_terms(mpc.axis, gain, free_p[:, axis] - previous[:, axis], zeros,
                                           cfg.plan_consistency, 0.0, 0.0)
            h_ax, f_ax = h_ax + h_c, f_ax + f_c
        hess[sl, sl] = h_ax
        lin[sl] = f_ax
    w2, w1 = mpc.avoid.slack_weight, mpc.avoid.slack_linear_weight
    scale = np.array([1.0, 1.0, BRAKING_FACTOR, 1.0, NEAR_FACTOR])
    slack = np.arange(2 * hc, mpc.n)
    hess[slack, slack] = 2.0 * w2 * scale
    lin[slack] = w1 * scale
    return hess, lin


def free_reference(mpc: PlanarMPC, pos_xy, vel_xy, u_prev, gain, u_meas):
    """Free responses (Hp, 2) of both axes, as the MPC computed them axis by axis."""
    pairs = [mpc.axis.free_response(pos_xy[a], vel_xy[a], u_prev[a], gain, 0.0, u_meas[a]) for a in range(2)]
    return np.column_stack([p for p, _ in pairs]), np.column_stack([v for _, v in pairs])


def input_rows_reference(mpc: PlanarMPC, u_prev, bound):
    """Cumulative-move rows: |u(k+i)| <= bound, or back towards it at the fastest rate."""
    hc = mpc.hc
    cum = cumulative_rows(hc)
    rows = np.zeros((2 * hc, mpc.n))
    rows[:hc, :hc], rows[hc:, hc : 2 * hc] = cum, cum
    reach = mpc.cfg.delta_bound * np.arange(1, hc + 1)
    lower = np.concatenate([np.minimum(-bound, u + reach) - u for u in u_prev])
    upper = np.concatenate([np.maximum(bound, u - reach) - u for u in u_prev])
    return rows, lower, upper


def implied_mask(a, lower, lb, ub, first):
    """Rows kept by the presolve: the first ones, and those the box lb <= x <= ub does not imply."""
    low = np.minimum(a * lb, a * ub).sum(axis=1)
    keep = low < lower + 1e-9
    keep[:first] = True
    return keep


def close(got, want):
    scale = max(1.0, float(np.abs(want[np.isfinite(want)]).max(initial=0.0)))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * scale)


@pytest.mark.parametrize("name, consistency, speed", [("case1", 0.0, True), ("case2", 0.7, True),
                                                      ("case1", 0.0, False)])
def test_assembled_qp_equals_the_numpy_pieces(name, consistency, speed):
    sc = load_scenario(name)
    cfg = sc.planar_mpc.model_copy(update={"plan_consistency": consistency,
                                           "max_speed": sc.planar_mpc.max_speed if speed else None})
    mpc = PlanarMPC(cfg, sc.avoidance, sc.dt, TABLE_I, DAQPSolver())
    hp, hc = cfg.prediction_horizon, cfg.control_horizon
    rng = np.random.default_rng(7)
    for trial in range(200):
        m = int(rng.integers(0, 120))
        normal = rng.normal(size=(m, 3))
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        if trial % 3 == 0:
            normal[: m // 2, 2] = 0.0  # horizontal planes, as many separating planes are
        kind = rng.integers(0, len(Kind), size=m)
        lead = np.where(kind == Kind.BRAKING, rng.uniform(0.0, 2.0, size=m), 0.0)
        hs = HalfSpaces(rng.integers(1, hp + 1, size=m), normal, rng.normal(size=m) * 3, kind, lead)
        gain = float(-sc.dt * rng.uniform(5.0, 12.0) / TABLE_I.mass)
        pos_xy, vel_xy = rng.normal(size=2) * 4, rng.normal(size=2)
        u_prev = rng.uniform(-0.3, 0.3, 2)  # sometimes outside the bound
        u_meas = rng.uniform(-0.2, 0.2, 2)
        bound = cfg.input_bound * rng.choice([1.0, 0.5])
        ref_p, ref_v, previous = (rng.normal(size=(hp, 2)) * 3 for _ in range(3))
        z_plan = rng.normal(size=hp) - 2.0
        qp, free_p, free_v = mpc._assemble(hs, gain, bound, pos_xy, vel_xy, u_prev, u_meas, ref_p, ref_v, z_plan,
                                           previous)
        want_p, want_v = free_reference(mpc, pos_xy, vel_xy, u_prev, gain, u_meas)
        assert np.array_equal(free_p, want_p) and np.array_equal(free_v, want_v)  # the same kernel
        hess, lin = cost_reference(mpc, gain, free_p, free_v, ref_p, ref_v, previous)
        close(qp.H, hess)
        close(qp.f, lin)
        in_rows, in_lower, in_upper = input_rows_reference(mpc, u_prev, bound)
        hs_rows, hs_lower = halfspace_rows_reference(mpc, hs, gain, free_p, free_v, z_plan)
        parts = [in_rows, hs_rows]
        lowers = [in_lower, hs_lower]
        if speed:
            sp_rows, sp_lower = speed_rows_reference(mpc, gain, free_v)
            parts.append(sp_rows)
            lowers.append(sp_lower)
        want_a, want_lower = np.vstack(parts), np.concatenate(lowers)
        keep = implied_mask(want_a, want_lower, qp.lb, qp.ub, 2 * hc)
        assert qp.A.shape == want_a[keep].shape
        close(qp.A, want_a[keep])
        close(qp.lower, want_lower[keep])
        assert np.array_equal(qp.upper[: 2 * hc], in_upper) and np.all(qp.upper[2 * hc :] == np.inf)
        assert not qp.eq.any()
        x = rng.normal(size=mpc.n)
        pos, vel = mpc._plan(x, gain, free_p, free_v, z_plan)
        moves = np.column_stack((x[:hc], x[hc : 2 * hc]))
        close(pos[:, :2], free_p + gain * mpc.axis.sp @ moves)
        close(vel, free_v + gain * mpc.axis.sv @ moves)
        assert np.array_equal(pos[:, 2], z_plan)


def test_dropped_rows_change_no_optimum():
    """The rows the presolve drops are met by every x in the box, and the QP with all rows has
    the same optimum (quadprog, an independent solver, on the full QP; DAQP on the reduced one)."""
    from solvers import solve_with_quadprog

    sc = load_scenario("case1")
    mpc = PlanarMPC(sc.planar_mpc, sc.avoidance, sc.dt, TABLE_I, DAQPSolver(warm_start=False))
    hp, hc = sc.planar_mpc.prediction_horizon, sc.planar_mpc.control_horizon
    rng = np.random.default_rng(5)
    dropped_total = solved = active = 0
    for _ in range(150):
        m = int(rng.integers(5, 80))
        normal = rng.normal(size=(m, 3))
        normal[:, 2] *= 0.2
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        kind = rng.integers(0, 2, size=m)
        # planes up to 1.5 m behind the start (at z = -2 m), some just ahead: some bind, many cannot
        offset = -rng.uniform(-0.2, 1.5, size=m) - 2.0 * normal[:, 2]
        hs = HalfSpaces(rng.integers(1, hp + 1, size=m), normal, offset, kind, np.zeros(m))
        gain = float(-sc.dt * 9.81)
        z_plan = np.full(hp, -2.0)
        args = (gain, sc.planar_mpc.input_bound, np.zeros(2), rng.normal(size=2), rng.uniform(-0.1, 0.1, 2),
                np.zeros(2), np.zeros((hp, 2)), np.zeros((hp, 2)), z_plan, np.zeros((hp, 2)))
        qp, free_p, free_v = mpc._assemble(hs, *args)
        full_rows = qp.A.shape[0]
        # the same QP without the presolve: the half-space and speed rows from the references
        hs_rows, hs_lower = halfspace_rows_reference(mpc, hs, gain, free_p, free_v, z_plan)
        sp_rows, sp_lower = speed_rows_reference(mpc, gain, free_v)
        rows = np.vstack((hs_rows, sp_rows))
        lows = np.concatenate((hs_lower, sp_lower))
        keep = implied_mask(rows, lows, qp.lb, qp.ub, 0)
        dropped_total += int((~keep).sum())
        assert full_rows == 2 * hc + int(keep.sum())
        for x in rng.uniform(qp.lb, np.minimum(qp.ub, 10.0), size=(50, mpc.n)):
            assert np.all(rows[~keep] @ x >= lows[~keep] - 1e-12)
        full = QuadraticProgram(qp.H, qp.f, qp.lb, qp.ub, np.vstack((qp.A[: 2 * hc], rows)),
                                np.concatenate((qp.lower[: 2 * hc], lows)),
                                np.concatenate((qp.upper[: 2 * hc], np.full(lows.size, np.inf))),
                                np.zeros(2 * hc + lows.size, dtype=bool))
        reduced = mpc.solver.solve(qp)
        ref = solve_with_quadprog(full)
        if reduced.status is QPStatus.OPTIMAL and ref is not None:
            np.testing.assert_allclose(reduced.x, ref, rtol=1e-6, atol=1e-7)
            solved += 1
            active += int(np.sum(np.abs(qp.A[2 * hc :] @ reduced.x - qp.lower[2 * hc :]) < 1e-7))
    assert dropped_total > 1000 and solved > 100 and active > 50, (dropped_total, solved, active)


def test_row_keys_by_source_stay_put_when_other_rows_come_and_go():
    """With every row's source known, a row's key is (kind, source, step) in a key space of fixed
    size, so the warm start finds it again after a neighbour's rows left; one unknown source
    (-1) and every row is keyed by its index, as before."""
    sc = load_scenario("case1")
    n_src = 6
    mpc = PlanarMPC(sc.planar_mpc, sc.avoidance, sc.dt, TABLE_I, DAQPSolver(), sources=(n_src, 2, 4))
    hp, hc = sc.planar_mpc.prediction_horizon, sc.planar_mpc.control_horizon
    steps = np.tile(np.arange(2, hp + 1), 3)
    source = np.repeat([4, 1, 5], hp - 1)
    normal = np.tile([1.0, 0.0, 0.0], (steps.size, 1))
    offset = np.full(steps.size, 10.0)  # far ahead: no row is implied by the box, all are kept
    kind = np.full(steps.size, Kind.AGENT)
    args = (float(-sc.dt * 9.81), sc.planar_mpc.input_bound, np.zeros(2), np.zeros(2), np.zeros(2), np.zeros(2),
            np.zeros((hp, 2)), np.zeros((hp, 2)), np.full(hp, -2.0), np.zeros((hp, 2)))

    def keys(rows: np.ndarray, src: np.ndarray):
        hs = HalfSpaces(steps[rows], normal[rows], offset[rows], kind[rows], np.zeros(rows.size), src[rows])
        qp, _, _ = mpc._assemble(hs, *args)
        assert qp.A.shape[0] >= 2 * hc + rows.size  # every half-space row kept (speed rows may be implied)
        assert np.all(qp.row_keys[2 * hc + rows.size:] >= qp.n_keys - mpc._n_speed_rows())  # speed rows: last keys
        return qp.row_keys[: 2 * hc + rows.size], qp.n_keys

    all_rows = np.arange(steps.size)
    without_first = all_rows[hp - 1:]  # neighbour 4 has gone
    k_all, n_all = keys(all_rows, source)
    k_less, n_less = keys(without_first, source)
    n_speed = mpc._n_speed_rows()
    assert n_all == n_less == mpc.n_keys_by_source == 2 * hc + (n_src + 2 + 4) * (hp + 1) + n_speed
    hs_all, hs_less = k_all[2 * hc:], k_less[2 * hc:]
    np.testing.assert_array_equal(hs_less, hs_all[hp - 1:])  # the same rows, the same keys
    want = 2 * hc + source * (hp + 1) + steps  # agent rows' keys come first
    np.testing.assert_array_equal(hs_all, want)
    assert len(set(k_all.tolist())) == k_all.size  # one key per row
    unknown = source.copy()
    unknown[7] = n_src  # out of range, as -1 (unknown) would be
    k_idx, n_idx = keys(all_rows, unknown)
    assert n_idx == 2 * hc + steps.size + n_speed
    np.testing.assert_array_equal(k_idx[2 * hc:], 2 * hc + all_rows)
