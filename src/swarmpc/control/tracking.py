"""Shared pieces of the LAMPC cost (9) and (17): quadratic tracking terms in the moves."""

from __future__ import annotations

import numpy as np


def tracking_terms(
    gain_p: np.ndarray,
    gain_v: np.ndarray,
    err_p: np.ndarray,
    err_v: np.ndarray,
    q_position: float,
    q_velocity: float,
    r: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Hessian and linear term of one axis' cost in its moves ΔU.

    With predicted positions P = P_free + gain_p ΔU and velocities V = V_free + gain_v ΔU
    (shapes (Hp, Hc)), errors err_p = P_free - P_ref, err_v = V_free - V_ref (Hp,), the cost

        J = q1 |P - P_ref|^2 + q2 |V - V_ref|^2 + r |ΔU|^2                  (eqs. 9, 17)

    equals 0.5 ΔU^T H ΔU + f^T ΔU + const with H, f returned here (H: (Hc, Hc), f: (Hc,)).
    """
    hess = 2.0 * (q_position * gain_p.T @ gain_p + q_velocity * gain_v.T @ gain_v)
    hess[np.diag_indices_from(hess)] += 2.0 * r
    lin = 2.0 * (q_position * gain_p.T @ err_p + q_velocity * gain_v.T @ err_v)
    return hess, lin


def axis_tracking_terms(
    axis, beta: float, err_p: np.ndarray, err_v: np.ndarray, q_position: float, q_velocity: float, r: float
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`tracking_terms` for gains beta * axis.sp, beta * axis.sv, using the axis' constant
    Gram matrices (only the scalar beta_k changes from step to step).

    The weighted Gram matrix q_position sp^T sp + q_velocity sv^T sv is computed once per axis
    and pair of weights (:meth:`CondensedAxis.weighted_gram`); the rest is the same arithmetic
    in the same order as before, so H and f are unchanged to the bit."""
    return axis_tracking_hessian(axis, beta, q_position, q_velocity, r), axis_tracking_linear(
        axis, beta, err_p, err_v, q_position, q_velocity)


def axis_tracking_hessian(axis, beta: float, q_position: float, q_velocity: float, r: float) -> np.ndarray:
    """The H of :func:`axis_tracking_terms` (it does not depend on the errors: the x and y axes of
    the planar MPC share it)."""
    hess = (2.0 * beta * beta) * axis.weighted_gram(q_position, q_velocity)
    hess.reshape(-1)[:: hess.shape[0] + 1] += 2.0 * r  # the diagonal (a view: hess is fresh, C order)
    return hess


def axis_tracking_linear(axis, beta: float, err_p: np.ndarray, err_v: np.ndarray, q_position: float,
                         q_velocity: float) -> np.ndarray:
    """The f of :func:`axis_tracking_terms`."""
    return (2.0 * beta) * (q_position * (axis.sp_t @ err_p) + q_velocity * (axis.sv_t @ err_v))


def cumulative_rows(hc: int) -> np.ndarray:
    """(Hc, Hc) lower-triangular ones: row i gives sum_{j<=i} Δu_j = u(k+i) - u(k-1)."""
    return np.tril(np.ones((hc, hc)))
