"""Altitude LAMPC, eqs. (8)-(10): thrust moves Δf_t over Hc, predictions over Hp."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numba import njit

from ..dynamics.prediction import CondensedAxis, _free_response, axis_plan
from ..dynamics.vehicle import Vehicle
from ..scenario.schema import AltitudeMPCConfig
from .qp import QPSolution, QPStatus, QuadraticProgram
from .tracking import axis_terms_into, cumulative_rows


class Fallback(str, Enum):
    """What an MPC did when its first problem could not be solved."""

    NONE = "none"  #: the problem as posed was solved
    SOFT = "soft"  #: hard constraints relaxed into heavy penalties (terminal (10g-h), or keep-outs)
    HOLD = "hold"  #: nothing solvable: previous input held (Δ = 0)


@dataclass(frozen=True)
class MPCOutcome:
    """One MPC solve: applied input, plan, and what the solver did.

    u: applied input(s) at step k. moves: (Hc,) or (2 Hc,) optimal moves.
    positions: (Hp,) predicted positions per axis at h = 1..Hp (stacked (Hp, n_axes) for planar).
    fallback: :class:`Fallback`. solve_time: s over all QP calls. slack: keep-out slack used (m),
    near_slack: the part of it on rows of the first prediction steps, which safety rests on.
    """

    u: np.ndarray
    moves: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    status: QPStatus
    fallback: Fallback
    solve_time: float
    iterations: int
    slack: float = 0.0
    near_slack: float = 0.0


class AltitudeMPC:
    """z-axis LAMPC with the adaptive model (7).

    Decision: Δf_t(k..k+Hc-1). Constraints: |Δf_t| <= delta_bound (10e), |f_t| <= thrust_bound
    (10f) over the Hc moves (then held, 10d), terminal e_z(Hp) = 0 and ė_z(Hp) = 0 (10g-h).
    When the terminal equalities make the problem infeasible (it happens in the first ~0.4 s of a
    climb: 3 moves cannot do it under the bounds) they become a penalty of weight
    ``terminal_soft_weight`` on both terminal errors (:attr:`Fallback.SOFT`).
    """

    def __init__(self, config: AltitudeMPCConfig, ts: float, vehicle: Vehicle, solver) -> None:
        self.cfg = config
        self.ts = ts
        self.vehicle = vehicle
        self.solver = solver
        self.axis = CondensedAxis(ts, config.prediction_horizon, config.control_horizon)
        hc = config.control_horizon
        self._cum = cumulative_rows(hc)
        self._lb = np.full(hc, -config.delta_bound)
        self._ub = np.full(hc, config.delta_bound)
        # constant per MPC: computed once (same values as the per-step expressions they replace)
        self._beta_scale = -(ts / vehicle.mass)
        self._gamma = ts * vehicle.gravity
        self.hc = hc
        self._thrust_lower, self._thrust_bound = config.thrust_lower, config.thrust_bound  # N, (10f)
        self._response = self.axis.response_constants()
        self._gram = self.axis.weighted_gram(config.q_position, config.q_velocity)
        self._eq_rows = np.zeros(hc, dtype=bool)
        self._eq_terminal = np.concatenate((self._eq_rows, [True, True]))

    def update(
        self,
        z: float,
        z_rate: float,
        phi: float,
        theta: float,
        thrust_prev: float,
        z_ref: np.ndarray,
        z_rate_ref: np.ndarray,
    ) -> MPCOutcome:
        """Solve (8)-(10) at step k.

        Args:
            z, z_rate: altitude (m, NED) and its inertial rate (m/s) now.
            phi, theta: measured roll and pitch (rad), for B_k of (7).
            thrust_prev: f_t(k-1), N.
            z_ref, z_rate_ref: (Hp,) references at k+1..k+Hp.
        """
        cfg, axis = self.cfg, self.axis
        beta = self._beta_scale * math.cos(phi) * math.cos(theta)  # B_k of (7)
        hc, terminal = self.hc, cfg.terminal_constraints
        m = hc + 2 if terminal else hc
        hess, lin, a = np.zeros((hc, hc)), np.zeros(hc), np.empty((m, hc))
        lower, upper = np.empty(m), np.empty(m)
        p_free, v_free, err_end = np.empty(axis.hp), np.empty(axis.hp), np.empty(2)
        altitude_qp(float(z), float(z_rate), float(thrust_prev), float(beta), self._gamma, *self._response,
                    axis.sp, axis.sv, self._gram, cfg.q_position, cfg.q_velocity, cfg.r,
                    z_ref, z_rate_ref, self._cum, self._thrust_lower - thrust_prev, self._thrust_bound - thrust_prev,
                    terminal,
                    hess, lin, a, lower, upper, p_free, v_free, err_end)
        bound = cfg.thrust_bound

        solutions: list[QPSolution] = []
        fallback = Fallback.NONE
        if terminal:
            # rows: cumulative moves (10f), then e_z(Hp) = 0 and ė_z(Hp) = 0 (10g-h)
            solutions.append(self.solver.solve(
                QuadraticProgram(hess, lin, self._lb, self._ub, a, lower, upper, self._eq_terminal)))
            if solutions[-1].status is not QPStatus.OPTIMAL:
                fallback = Fallback.SOFT
                w = 2.0 * cfg.terminal_soft_weight
                gain_p, gain_v = beta * axis.sp[-1], beta * axis.sv[-1]
                hess = hess + w * (np.outer(gain_p, gain_p) + np.outer(gain_v, gain_v))
                lin = lin + w * (gain_p * err_end[0] + gain_v * err_end[1])
        if not solutions or fallback is Fallback.SOFT:
            solutions.append(self.solver.solve(
                QuadraticProgram(hess, lin, self._lb, self._ub, a[:hc], lower[:hc], upper[:hc], self._eq_rows)))
        sol = solutions[-1]
        moves = sol.x
        if sol.status is not QPStatus.OPTIMAL:
            fallback, moves = Fallback.HOLD, np.zeros(cfg.control_horizon)
        positions, velocities = axis_plan(np.ascontiguousarray(moves, dtype=float), float(beta), axis.sp, axis.sv,
                                          p_free, v_free)
        thrust = float(min(max(thrust_prev + moves[0], self._thrust_lower), bound))  # np.clip, for a scalar
        if len(solutions) == 1:
            solve_time, iterations = sol.solve_time, sol.iterations
        else:
            solve_time = sum(s.solve_time for s in solutions)
            iterations = sum(s.iterations for s in solutions)
        return MPCOutcome(
            u=np.array([thrust]), moves=moves, positions=positions, velocities=velocities,
            status=solutions[0].status, fallback=fallback, solve_time=solve_time, iterations=iterations,
        )


@njit(cache=True)
def altitude_qp(z, z_rate, thrust_prev, beta, gamma, fr_ts, fr_steps, fr_v_prev, fr_v_meas, fr_p_prev, fr_p_meas,
                fr_gamma_p, sp, sv, gram, q1, q2, r, z_ref, z_rate_ref, cum, low, up, terminal,
                hess, lin, a, lower, upper, p_free, v_free, err_end):
    """The altitude QP (8)-(10) in one call: the free response G of (7) (all moves zero) into
    ``p_free``/``v_free`` (Hp,), the cost (9) into zeroed ``hess`` (Hc, Hc) and ``lin`` (Hc,), the
    rows (10f) u(k+i) - u(k-1) within [low, up] and, when ``terminal``, e_z(Hp) = 0 and
    ė_z(Hp) = 0 (10g-h) into ``a``, ``lower``, ``upper``; the terminal errors of the free response
    into ``err_end`` (2,)."""
    hp, hc = sp.shape
    p, v = _free_response(z, z_rate, thrust_prev, thrust_prev, beta, gamma, fr_ts, fr_steps, fr_v_prev,
                          fr_v_meas, fr_p_prev, fr_p_meas, fr_gamma_p)
    err_p = np.empty(hp)
    err_v = np.empty(hp)
    for i in range(hp):
        p_free[i] = p[i]
        v_free[i] = v[i]
        err_p[i] = p[i] - z_ref[i]
        err_v[i] = v[i] - z_rate_ref[i]
    axis_terms_into(beta, sp, sv, gram, r, err_p, err_v, q1, q2, hess, lin, 0)
    for i in range(hc):
        for j in range(hc):
            a[i, j] = cum[i, j]
        lower[i] = low
        upper[i] = up
    err_end[0], err_end[1] = err_p[hp - 1], err_v[hp - 1]
    if terminal:
        for j in range(hc):
            a[hc, j] = beta * sp[hp - 1, j]
            a[hc + 1, j] = beta * sv[hp - 1, j]
        lower[hc] = upper[hc] = -err_p[hp - 1]
        lower[hc + 1] = upper[hc + 1] = -err_v[hp - 1]

