"""Shared pieces of the LAMPC cost (9) and (17): quadratic tracking terms in the moves."""

from __future__ import annotations

import numpy as np
from . import jit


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


@jit
def axis_terms_into(beta, sp, sv, gram, r, err_p, err_v, q1, q2, hess, lin, offset):
    """:func:`tracking_terms` for gains beta * sp, beta * sv (one axis of a condensed model, see
    :class:`~swarmpc.dynamics.prediction.CondensedAxis`), added into the block of ``hess`` and
    ``lin`` that starts at ``offset``:

        H += 2 beta^2 gram + 2 r I,      f += 2 beta (q1 Sp^T e_p + q2 Sv^T e_v)

    ``gram`` is the axis' constant weighted Gram matrix q1 Sp^T Sp + q2 Sv^T Sv
    (:meth:`CondensedAxis.weighted_gram`): only the scalar beta_k changes between steps. Compiled
    (one call, no temporaries); ``tests/test_prediction.py`` checks it against :func:`tracking_terms`."""
    hp, hc = sp.shape
    b2 = 2.0 * beta * beta
    for i in range(hc):
        for j in range(hc):
            hess[offset + i, offset + j] += b2 * gram[i, j]
        hess[offset + i, offset + i] += 2.0 * r
        dp = 0.0
        dv = 0.0
        for h in range(hp):
            dp += sp[h, i] * err_p[h]
            dv += sv[h, i] * err_v[h]
        lin[offset + i] += (2.0 * beta) * (q1 * dp + q2 * dv)


def cumulative_rows(hc: int) -> np.ndarray:
    """(Hc, Hc) lower-triangular ones: row i gives sum_{j<=i} Δu_j = u(k+i) - u(k-1)."""
    return np.tril(np.ones((hc, hc)))
