"""Altitude LAMPC, eqs. (8)-(10): thrust moves Δf_t over Hc, predictions over Hp."""

from __future__ import annotations

import time
from enum import Enum
from typing import NamedTuple

import numpy as np

from ..dynamics.prediction import CondensedAxis, axis_plan
from ..dynamics.vehicle import Vehicle
from ..scenario.schema import AltitudeMPCConfig
from ..kernels import mpc_step as compiled_mpc
from .qp import QPSolution, QPStatus, QuadraticProgram
from ..kernels import packed
from ..kernels.altitude_rows import (AltitudeConstants, adaptive_gain, altitude_constants, altitude_qp, clipped_thrust,
                                     soften_terminal)
from ..kernels.tracking import cumulative_rows


class Fallback(str, Enum):
    """What an MPC did when its first problem could not be solved."""

    NONE = "none"  #: the problem as posed was solved
    SOFT = "soft"  #: hard constraints relaxed into heavy penalties (terminal (10g-h), or keep-outs)
    HOLD = "hold"  #: nothing solvable: previous input held (Δ = 0)


class MPCOutcome(NamedTuple):
    """One MPC solve: applied input, plan, and what the solver did (immutable; a NamedTuple, made
    twice per agent-step: 4x cheaper to build than a frozen dataclass).

    u: applied input(s) at step k. moves: (Hc,) or (2 Hc,) optimal moves.
    positions: (Hp,) predicted positions per axis at h = 1..Hp (stacked (Hp, n_axes) for planar).
    fallback: :class:`Fallback`. solve_time: s building and solving the QPs. slack: keep-out slack used (m),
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


class AltitudeMPC(compiled_mpc.CompiledStepOwner):
    """z-axis LAMPC with the adaptive model (7).

    Decision: Δf_t(k..k+Hc-1). Constraints: |Δf_t| <= delta_bound (10e), |f_t| <= thrust_bound
    (10f) over the Hc moves (then held, 10d), terminal e_z(Hp) = 0 and ė_z(Hp) = 0 (10g-h).
    When the terminal equalities make the problem infeasible (it happens in the first ~0.4 s of a
    climb: 3 moves cannot do it under the bounds) they become a penalty of weight
    ``terminal_soft_weight`` on both terminal errors (:attr:`Fallback.SOFT`).
    """

    step_class = compiled_mpc.AltitudeStep

    def __init__(self, config: AltitudeMPCConfig, ts: float, vehicle: Vehicle, solver) -> None:
        self.cfg = config
        self.ts = ts
        self.vehicle = vehicle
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
        self._soft_w = 2.0 * config.terminal_soft_weight
        consts = AltitudeConstants(
            self._gamma, *self._response, sp=self.axis.sp, sv=self.axis.sv, gram=self._gram, q1=config.q_position,
            q2=config.q_velocity, r=config.r, cum=self._cum, terminal=config.terminal_constraints, lb=self._lb,
            ub=self._ub, eq_terminal=self._eq_terminal, eq_rows=self._eq_rows, soft_w=self._soft_w)
        self._consts = packed.pack_checked(consts, altitude_constants)  # altitude_qp's
        self.solver = solver  # last: also sets self._compiled (CompiledStepOwner)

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
        beta = self.gain(phi, theta)
        args = self.step_args(z, z_rate, thrust_prev, beta, z_ref, z_rate_ref)
        t0 = time.perf_counter()
        solved = self._solve(args, beta)
        return self.outcome(*solved, thrust_prev, time.perf_counter() - t0)

    def gain(self, phi: float, theta: float) -> float:
        """B_k of (7) at the measured roll and pitch."""
        return adaptive_gain(self._beta_scale, float(phi), float(theta))

    def step_args(self, z, z_rate, thrust_prev, beta, z_ref, z_rate_ref) -> tuple:
        """:func:`~.altitude_rows.altitude_qp`'s per-step arguments."""
        return (float(z), float(z_rate), float(thrust_prev), beta, z_ref, z_rate_ref,
                self._thrust_lower - thrust_prev, self._thrust_bound - thrust_prev)

    def outcome(self, moves, status, last, solves, iterations, plan, thrust_prev, solve_time) -> MPCOutcome:
        """The step's result from what the solves gave (:meth:`_solve`'s tuple): the fallback and
        the thrust f_t(k) within (10f)."""
        positions, velocities = plan
        thrust = clipped_thrust(float(thrust_prev), float(moves[0]), self._thrust_lower, self._thrust_bound)
        return MPCOutcome(np.array([thrust]), moves, positions, velocities, status, self.fallback(solves, last),
                          solve_time, iterations)

    def fallback(self, solves: int, last: QPStatus) -> Fallback:
        """What the step fell back to, from the number of solves and the last one's status."""
        if last is not QPStatus.OPTIMAL:
            return Fallback.HOLD
        return Fallback.NONE if solves == 1 or not self.cfg.terminal_constraints else Fallback.SOFT

    def _solve(self, args: tuple, beta: float):
        """The solves through the solver object (the reference step; with DAQP the compiled agent
        step makes the same ones, :func:`~swarmpc.kernels.mpc_step.altitude_step`): (moves, status of the first solve, of the last, solves, iterations, plan),
        the moves zero and the plan the previous thrust held's when the last solve is not optimal."""
        cfg, axis, hc = self.cfg, self.axis, self.hc
        terminal = cfg.terminal_constraints
        m = hc + 2 if terminal else hc
        hess, lin, a = np.empty((hc, hc)), np.empty(hc), np.empty((m, hc))
        lower, upper = np.empty(m), np.empty(m)
        p_free, v_free, err_end = np.empty(axis.hp), np.empty(axis.hp), np.empty(2)
        altitude_qp(*args, self._consts, hess, lin, a, lower, upper, p_free, v_free, err_end)
        solutions: list[QPSolution] = []
        if terminal:
            # rows: cumulative moves (10f), then e_z(Hp) = 0 and ė_z(Hp) = 0 (10g-h)
            solutions.append(self.solver.solve(
                QuadraticProgram(hess, lin, self._lb, self._ub, a, lower, upper, self._eq_terminal)))
            if solutions[-1].status is not QPStatus.OPTIMAL:  # penalise the terminal errors instead
                hess, lin = hess.copy(), lin.copy()  # the first QP keeps its own
                soften_terminal(beta, axis.sp, axis.sv, err_end, self._soft_w, hess, lin)
        if not solutions or solutions[-1].status is not QPStatus.OPTIMAL:
            solutions.append(self.solver.solve(
                QuadraticProgram(hess, lin, self._lb, self._ub, a[:hc], lower[:hc], upper[:hc], self._eq_rows)))
        last = solutions[-1]
        moves = np.ascontiguousarray(last.x, dtype=float) if last.status is QPStatus.OPTIMAL else np.zeros(hc)
        plan = axis_plan(moves, beta, axis.sp, axis.sv, p_free, v_free)
        return moves, solutions[0].status, last.status, len(solutions), sum(s.iterations for s in solutions), plan
