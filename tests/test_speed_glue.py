"""The controller's glue fast paths (compiled half-space and speed rows of the planar MPC, the
one-attitude rotation) equal, to the bit, the NumPy code they replace (kept here as references)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc.control.planar import PlanarMPC
from swarmpc.control.qp import DAQPSolver
from swarmpc.coordination.constraints import HalfSpaces, Kind
from swarmpc.dynamics.rigid_body import inertial_velocities, rotation_matrices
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


def test_speed_rows_bit_identical():
    sc = load_scenario("case1")
    mpc = PlanarMPC(sc.planar_mpc, sc.avoidance, sc.dt, TABLE_I, DAQPSolver())
    hp = sc.planar_mpc.prediction_horizon
    rng = np.random.default_rng(11)
    for _ in range(300):
        gain = float(-sc.dt * rng.uniform(5.0, 12.0) / TABLE_I.mass)
        free_v = rng.normal(size=(hp, 2)) * rng.choice([0.01, 1.0, 4.0])
        want_rows, want_lower = speed_rows_reference(mpc, gain, free_v)
        rows, lower = np.zeros_like(want_rows), np.empty(want_lower.size)
        assert mpc._n_speed_rows() == want_lower.size
        mpc._speed_rows(gain, free_v, rows, lower)
        assert np.array_equal(rows, want_rows) and np.array_equal(lower, want_lower)


@pytest.mark.parametrize("name", ["case1", "case2"])
def test_halfspace_rows_bit_identical(name):
    sc = load_scenario(name)
    mpc = PlanarMPC(sc.planar_mpc, sc.avoidance, sc.dt, TABLE_I, DAQPSolver())
    hp = sc.planar_mpc.prediction_horizon
    rng = np.random.default_rng(7)
    for trial in range(300):
        m = int(rng.integers(0, 120))
        normal = rng.normal(size=(m, 3))
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        if trial % 3 == 0:
            normal[: m // 2, 2] = 0.0  # horizontal planes, as many separating planes are
        kind = rng.integers(0, len(Kind), size=m)
        lead = np.where(kind == Kind.BRAKING, rng.uniform(0.0, 2.0, size=m), 0.0)
        hs = HalfSpaces(rng.integers(1, hp + 1, size=m), normal, rng.normal(size=m) * 3, kind, lead)
        gain = float(-sc.dt * rng.uniform(5.0, 12.0) / TABLE_I.mass)
        free_p, free_v = rng.normal(size=(hp, 2)) * 4, rng.normal(size=(hp, 2))
        z_plan = rng.normal(size=hp) - 2.0
        want_rows, want_lower = halfspace_rows_reference(mpc, hs, gain, free_p, free_v, z_plan)
        rows, lower = np.zeros((m, mpc.n)), np.empty(m)
        mpc._halfspace_rows(hs, gain, free_p, free_v, z_plan, rows, lower)
        assert np.array_equal(rows, want_rows) and np.array_equal(lower, want_lower)
        assert np.array_equal(np.signbit(lower), np.signbit(want_lower))


def rotation_matrices_reference(phi, theta, psi):
    """rotation_matrices as it was (every element an array operation)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    rot = np.empty(np.shape(phi) + (3, 3))
    rot[..., 0, 0] = ct * cp
    rot[..., 0, 1] = sf * st * cp - cf * sp
    rot[..., 0, 2] = cf * st * cp + sf * sp
    rot[..., 1, 0] = ct * sp
    rot[..., 1, 1] = sf * st * sp + cf * cp
    rot[..., 1, 2] = cf * st * sp - sf * cp
    rot[..., 2, 0] = -st
    rot[..., 2, 1] = sf * ct
    rot[..., 2, 2] = cf * ct
    return rot


def test_rotation_matrices_bit_identical():
    """One attitude's products are now computed on scalars (the same IEEE operations)."""
    rng = np.random.default_rng(13)
    for shape in ((1,), (4,), (), (2, 3)):
        for _ in range(300):
            ang = rng.normal(size=(3,) + shape) * rng.choice([0.01, 0.5, 3.0])
            assert np.array_equal(rotation_matrices(*ang), rotation_matrices_reference(*ang))
    for _ in range(300):
        state = rng.normal(size=(1, 12))
        rot = rotation_matrices_reference(state[:, 3], state[:, 4], state[:, 5])
        assert np.array_equal(inertial_velocities(state), np.einsum("nij,nj->ni", rot, state[:, 6:9]))


def cost_reference(mpc: PlanarMPC, gain, free_p, free_v, ref_p, ref_v, previous):
    """PlanarMPC._cost as it was (one axis_tracking_terms call per axis and term)."""
    from swarmpc.control.planar import BRAKING_FACTOR, NEAR_FACTOR
    from swarmpc.control.tracking import axis_tracking_terms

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


@pytest.mark.parametrize("consistency", [0.0, 0.7])
def test_cost_bit_identical(consistency):
    sc = load_scenario("case1")
    cfg = sc.planar_mpc.model_copy(update={"plan_consistency": consistency})
    mpc = PlanarMPC(cfg, sc.avoidance, sc.dt, TABLE_I, DAQPSolver())
    hp = cfg.prediction_horizon
    rng = np.random.default_rng(17)
    for _ in range(200):
        gain = float(-sc.dt * rng.uniform(5.0, 12.0) / TABLE_I.mass)
        free_p, free_v, ref_p, ref_v, previous = (rng.normal(size=(hp, 2)) * 3 for _ in range(5))
        got = mpc._cost(gain, free_p, free_v, ref_p, ref_v, previous)
        want = cost_reference(mpc, gain, free_p, free_v, ref_p, ref_v, previous)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
