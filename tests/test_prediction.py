"""Condensed prediction models of the LAMPCs, eqs. (7), (14), (15), (10c)-(10d), (18e)-(18h).

The reference is the step-by-step recursion x_{k+1} = A x_k + B u_k + G written here with
explicit matrices, with the input sequence u(k+i) = u(k-1) + sum_{j<=min(i,Hc-1)} Δu(k+j).
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc.dynamics.prediction import CondensedAxis, simulate_axis


def recursion(ts, p0, v0, inputs, beta, gamma):
    """x_{k+1} = A x_k + B u_k + G with A = [[1, Ts], [0, 1]], B = [0, beta], G = [0, gamma]."""
    A = np.array([[1.0, ts], [0.0, 1.0]])
    B = np.array([0.0, beta])
    Gv = np.array([0.0, gamma])
    x = np.array([p0, v0], dtype=float)
    out = []
    for u in inputs:
        x = A @ x + B * u + Gv
        out.append(x.copy())
    out = np.array(out)
    return out[:, 0], out[:, 1]


def held_inputs(u_prev, moves, hp):
    """u(k+i) for i = 0..Hp-1: cumulative moves, held after the last one (10c-10d)."""
    hc = moves.size
    cum = u_prev + np.cumsum(moves)
    return np.array([cum[min(i, hc - 1)] for i in range(hp)])


CASES = [
    (0.02, 40, 3),  # altitude, Table II
    (0.02, 40, 6),  # x-y, Table II
    (0.05, 10, 10),  # Hc = Hp
    (0.01, 7, 1),  # a single move
    (0.1, 2, 2),
]


@pytest.mark.parametrize("ts,hp,hc", CASES)
def test_condensed_equals_recursion_for_random_moves(ts, hp, hc):
    rng = np.random.default_rng(hp * 100 + hc)
    axis = CondensedAxis(ts, hp, hc)
    assert axis.sp.shape == (hp, hc) and axis.sv.shape == (hp, hc) and axis.move_to_input.shape == (hp, hc)
    for _ in range(20):
        p0, v0, u_prev = rng.normal(size=3) * [3.0, 1.0, 5.0]
        beta = rng.normal() * 0.2
        gamma = rng.choice([0.0, ts * 9.81, rng.normal()])
        moves = rng.normal(size=hc)
        p_ref, v_ref = recursion(ts, p0, v0, held_inputs(u_prev, moves, hp), beta, gamma)
        p_free, v_free = axis.free_response(p0, v0, u_prev, beta, gamma)
        np.testing.assert_allclose(p_free + beta * axis.sp @ moves, p_ref, atol=1e-10, rtol=1e-12)
        np.testing.assert_allclose(v_free + beta * axis.sv @ moves, v_ref, atol=1e-10, rtol=1e-12)


@pytest.mark.parametrize("ts,hp,hc", CASES)
def test_free_response_is_the_recursion_with_inputs_held(ts, hp, hc):
    axis = CondensedAxis(ts, hp, hc)
    p_ref, v_ref = recursion(ts, 1.5, -0.3, np.full(hp, 9.81), -ts / 1.0, ts * 9.81)  # hover: v stays
    p_free, v_free = axis.free_response(1.5, -0.3, 9.81, -ts / 1.0, ts * 9.81)
    np.testing.assert_allclose(p_free, p_ref, atol=1e-12)
    np.testing.assert_allclose(v_free, v_ref, atol=1e-12)
    np.testing.assert_allclose(v_free, -0.3, atol=1e-12)  # hover thrust cancels gravity
    np.testing.assert_allclose(p_free, 1.5 - 0.3 * ts * np.arange(1, hp + 1), atol=1e-12)


@pytest.mark.parametrize("ts,hp,hc", CASES)
def test_inputs_are_held_after_the_control_horizon(ts, hp, hc):
    rng = np.random.default_rng(3)
    axis = CondensedAxis(ts, hp, hc)
    moves = rng.normal(size=hc)
    u = axis.inputs(0.7, moves)
    np.testing.assert_allclose(u, held_inputs(0.7, moves, hp), atol=1e-12)
    np.testing.assert_allclose(u[hc - 1 :], u[hc - 1], atol=1e-12)
    np.testing.assert_allclose(np.diff(np.concatenate(([0.7], u)))[:hc], moves, atol=1e-12)


def test_structure_of_the_sensitivities():
    ts, hp, hc = 0.02, 40, 6
    axis = CondensedAxis(ts, hp, hc)
    # forward Euler: p(1) does not depend on the moves; v(1) depends only on the first one
    np.testing.assert_allclose(axis.sp[0], 0.0, atol=0)
    np.testing.assert_allclose(axis.sv[0], np.eye(hc)[0], atol=0)
    np.testing.assert_allclose(axis.sp[1], ts * np.eye(hc)[0], atol=1e-15)
    # a move j acts from step j on: v_h gains (h - j) for h > j, and is causal
    for h in range(1, hp + 1):
        for j in range(hc):
            assert axis.sv[h - 1, j] == pytest.approx(max(h - j, 0))
            # p_h = Ts * sum_{i<h} v_i
            assert axis.sp[h - 1, j] == pytest.approx(ts * sum(max(i - j, 0) for i in range(h)))


def test_simulate_axis_helper_matches_recursion():
    rng = np.random.default_rng(4)
    inputs = rng.normal(size=25)
    a = simulate_axis(0.03, 0.2, -1.0, inputs, -0.4, 0.1)
    b = recursion(0.03, 0.2, -1.0, inputs, -0.4, 0.1)
    np.testing.assert_allclose(a[0], b[0], atol=1e-12)
    np.testing.assert_allclose(a[1], b[1], atol=1e-12)


def test_prediction_is_affine_in_the_moves():
    rng = np.random.default_rng(5)
    axis = CondensedAxis(0.02, 30, 4)
    beta = -0.02 * 9.81

    def predict(m):
        p, v = axis.free_response(0.0, 0.0, 0.0, beta)
        return p + beta * axis.sp @ m

    m1, m2 = rng.normal(size=4), rng.normal(size=4)
    np.testing.assert_allclose(predict(m1 + m2), predict(m1) + predict(m2) - predict(np.zeros(4)), atol=1e-12)


def test_axis_tracking_terms_equal_the_general_form():
    """The compiled Gram-matrix cost (H, f added into a block) equals building it from the gains."""
    from swarmpc.kernels.tracking import axis_terms_into, tracking_terms

    rng = np.random.default_rng(7)
    for lag in (0.0, 0.67):
        axis = CondensedAxis(0.02, 40, 6, lag)
        beta = rng.uniform(-0.3, -0.1)
        ep, ev = rng.normal(size=40), rng.normal(size=40)
        h1, f1 = tracking_terms(beta * axis.sp, beta * axis.sv, ep, ev, 1.5, 0.5, 0.01)
        h2, f2 = np.zeros((8, 8)), np.zeros(8)
        axis_terms_into(beta, axis.sp, axis.sv, axis.weighted_gram(1.5, 0.5), 0.01, ep, ev, 1.5, 0.5, h2, f2, 1)
        np.testing.assert_allclose(h2[1:7, 1:7], h1, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(f2[1:7], f1, rtol=1e-12, atol=1e-14)
        assert not h2[0].any() and not h2[7].any() and f2[0] == f2[7] == 0.0  # only its block
