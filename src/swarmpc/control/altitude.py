"""Altitude LAMPC, eqs. (8)-(10): thrust moves Δf_t over Hc, predictions over Hp."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np

from ..dynamics.prediction import CondensedAxis
from ..dynamics.vehicle import Vehicle
from ..scenario.schema import AltitudeMPCConfig
from .qp import QPSolution, QPStatus, QuadraticProgram
from .tracking import axis_tracking_terms, cumulative_rows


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
        beta = self._beta_scale * np.cos(phi) * np.cos(theta)  # B_k of (7)
        p_free, v_free = axis.free_response(z, z_rate, thrust_prev, beta, self._gamma)  # G of (7)
        gain_p, gain_v = beta * axis.sp, beta * axis.sv
        err_p, err_v = p_free - z_ref, v_free - z_rate_ref
        hess, lin = axis_tracking_terms(axis, beta, err_p, err_v, cfg.q_position, cfg.q_velocity, cfg.r)
        bound = cfg.thrust_bound
        rows = self._cum
        hc = rows.shape[0]
        low, up = cfg.thrust_lower - thrust_prev, bound - thrust_prev

        solutions: list[QPSolution] = []
        fallback = Fallback.NONE
        if cfg.terminal_constraints:
            # rows: cumulative moves (10f), then e_z(Hp) = 0 and ė_z(Hp) = 0 (10g-h)
            a = np.empty((hc + 2, hc))
            a[:hc] = rows
            a[hc] = gain_p[-1]
            a[hc + 1] = gain_v[-1]
            lower, upper = np.empty(hc + 2), np.empty(hc + 2)
            lower[:hc] = low
            upper[:hc] = up
            lower[hc] = upper[hc] = -err_p[-1]
            lower[hc + 1] = upper[hc + 1] = -err_v[-1]
            qp = QuadraticProgram(hess, lin, self._lb, self._ub, a, lower, upper, self._eq_terminal)
            solutions.append(self.solver.solve(qp))
            if solutions[-1].status is not QPStatus.OPTIMAL:
                fallback = Fallback.SOFT
                w = 2.0 * cfg.terminal_soft_weight
                hess = hess + w * (np.outer(gain_p[-1], gain_p[-1]) + np.outer(gain_v[-1], gain_v[-1]))
                lin = lin + w * (gain_p[-1] * err_p[-1] + gain_v[-1] * err_v[-1])
        if not solutions or fallback is Fallback.SOFT:
            qp = QuadraticProgram(hess, lin, self._lb, self._ub, rows, np.full(hc, low), np.full(hc, up),
                                  self._eq_rows)
            solutions.append(self.solver.solve(qp))
        sol = solutions[-1]
        moves = sol.x
        if sol.status is not QPStatus.OPTIMAL:
            fallback, moves = Fallback.HOLD, np.zeros(cfg.control_horizon)
        positions = p_free + gain_p @ moves
        velocities = v_free + gain_v @ moves
        thrust = float(min(max(thrust_prev + moves[0], cfg.thrust_lower), bound))  # np.clip, for a scalar
        if len(solutions) == 1:
            solve_time, iterations = sol.solve_time, sol.iterations
        else:
            solve_time = sum(s.solve_time for s in solutions)
            iterations = sum(s.iterations for s in solutions)
        return MPCOutcome(
            u=np.array([thrust]), moves=moves, positions=positions, velocities=velocities,
            status=solutions[0].status, fallback=fallback, solve_time=solve_time, iterations=iterations,
        )
