"""X-Y plane LAMPC, eqs. (11)-(18), with the avoidance rows of eqs. (20)-(21).

Decision vector x = [Δu_x(k..k+Hc-1), Δu_y(k..k+Hc-1), s_agent, s_obstacle, s_braking, s_speed,
s_near]: the moves of the two virtual controls (11a-b), one slack per kind of row, and one slack
shared by the keep-out rows of the first NEAR_STEPS prediction steps (of either kind), penalised
NEAR_FACTOR times harder: the next positions are what safety at the next steps rests on, while
far rows only keep the plan heading somewhere feasible. The braking and speed rows (safe
formulation) have slacks of their own: when one of them cannot be met it must not loosen the
keep-out rows (each slack relaxes every row of its kind at once). In the safe formulation a far
row gets only (h/Hp)^2 of its slack (``_slack_weight``). The x and y models (14),
(15) share B_k = [0, -Ts f_t,k / m]^T computed from this step's thrust (from the altitude MPC).
Keep-out rows are half-spaces in 3D with the agent's own altitude plan fixed:

    n_x x(h) + n_y y(h) + s >= b - n_z z(h),      s >= 0, penalised by w2 s^2 + w1 s.

The slack is needed: x(1), y(1) do not depend on the moves (forward Euler), so a row at h = 1
cannot be met by the optimiser when agents start close or a plane moves.

Two solver paths share the cost: DAQP (keep-out spheres linearised around the previous plan,
re-linearised ``relinearizations`` times around the new one), and SLSQP on the nonconvex OCP
with true distances (the paper's SQP).
"""

from __future__ import annotations

import time

import numpy as np

from ..coordination.constraints import HalfSpaces, KeepOuts, Kind, keepout_distances, linearize
from ..dynamics.prediction import CondensedAxis
from ..dynamics.vehicle import Vehicle
from ..scenario.schema import AvoidanceConfig, Formulation, PlanarMPCConfig
from .altitude import Fallback, MPCOutcome
from .qp import QPStatus, QuadraticProgram, SLSQPSolver, qp_constraints, slsqp_minimize
from .planar_rows import halfspace_rows, slack_tables, speed_rows
from .tracking import axis_tracking_hessian, axis_tracking_linear, cumulative_rows

SLACK_CAP = 1e3  # m: upper bound on each slack (keeps the QP bounded)
N_SLACK = 5  # s_agent, s_obstacle, s_braking (by Kind), s_speed, s_near
SPEED = 3  # index of the speed-bound slack among the slacks
NEAR = 4  # index of the near slack among the slacks
NEAR_STEPS = 5  # rows at h <= NEAR_STEPS use the near slack
NEAR_FACTOR = 1e3  # near slack penalty / far slack penalty
BRAKING_FACTOR = 1.0  # braking slack penalty / far slack penalty
FAR_SLACK_POWER = 2  # far rows get (h / Hp)^FAR_SLACK_POWER of their slack
SPEED_DIRECTIONS = np.array([[np.cos(a), np.sin(a)] for a in np.arange(8) * np.pi / 4])  # octagon


class PlanarMPC:
    """Joint x-y LAMPC of one agent."""

    def __init__(
        self, config: PlanarMPCConfig, avoidance: AvoidanceConfig, ts: float, vehicle: Vehicle, solver
    ) -> None:
        self.cfg = config
        self.avoid = avoidance
        self.ts = ts
        self.vehicle = vehicle
        self.solver = solver
        self.nonconvex = isinstance(solver, SLSQPSolver)
        self.graded = avoidance.formulation is Formulation.SAFE  # graded far slack (safe formulation)
        hc = config.control_horizon
        self.hc = hc
        self.n = 2 * hc + N_SLACK
        lag = float(np.exp(-ts / config.attitude_lag)) if config.attitude_lag > 0 else 0.0
        self.axis = CondensedAxis(ts, config.prediction_horizon, hc, lag)
        cum = cumulative_rows(hc)
        self._input_rows = np.zeros((2 * hc, self.n))
        self._input_rows[:hc, :hc] = cum
        self._input_rows[hc:, hc : 2 * hc] = cum
        self._lb = np.concatenate((np.full(2 * hc, -config.delta_bound), np.zeros(N_SLACK)))
        self._ub = np.concatenate((np.full(2 * hc, config.delta_bound), np.full(N_SLACK, SLACK_CAP)))
        self._prev_x = np.zeros(self.n)
        # constant per MPC, computed once (the same values as the per-step expressions they replace)
        w2, w1 = avoidance.slack_weight, avoidance.slack_linear_weight
        scale = np.array([1.0, 1.0, BRAKING_FACTOR, 1.0, NEAR_FACTOR])
        self._slack_idx = np.arange(2 * hc, self.n)
        self._slack_h, self._slack_f = 2.0 * w2 * scale, w1 * scale
        self._zeros_hp = np.zeros(config.prediction_horizon)
        self._reach = config.delta_bound * np.arange(1, hc + 1)  # fastest return after i+1 moves
        self._speed = self._speed_constants(config.prediction_horizon)
        self._slack_w, self._slack_c = slack_tables(self._slack_weight, self._slack_column, config.prediction_horizon,
                                                    len(Kind))
        self._no_eq: dict[int, np.ndarray] = {}  # number of rows -> all-False eq flags (read-only)

    # -- problem pieces -------------------------------------------------------------------
    def _slack_weight(self, step: np.ndarray, kind: np.ndarray) -> np.ndarray:
        """How much of its slack each row gets: 1 for near and braking rows, (h / Hp)^2 for far
        rows, so that a slack that must relax a row at the end of the horizon (where plans are
        extrapolated and least reliable) relaxes the rows nearer in time much less; a far slack
        shared equally by all steps would let one infeasible row at h = Hp loosen the rows at
        h = NEAR_STEPS + 1, which become the near rows a few steps later."""
        far = (step > NEAR_STEPS) & (kind != Kind.BRAKING) & self.graded
        return np.where(far, (step / self.cfg.prediction_horizon) ** FAR_SLACK_POWER, 1.0)

    def _slack_column(self, step: np.ndarray, kind: np.ndarray) -> np.ndarray:
        """Decision-vector column of each row's slack: near rows share one, far rows one per kind."""
        return np.where((step <= NEAR_STEPS) & (kind != Kind.BRAKING), 2 * self.hc + NEAR, 2 * self.hc + kind)

    def _cost(self, gain, free_p, free_v, ref_p, ref_v, previous) -> tuple[np.ndarray, np.ndarray]:
        """Cost (17) in the decision vector, plus the plan-consistency term
        q_c |P - P_prev|^2 (own previous plan, shifted) when ``plan_consistency`` > 0, plus the
        slack penalties."""
        cfg, hc = self.cfg, self.hc
        hess = np.zeros((self.n, self.n))
        lin = np.zeros(self.n)
        h_ax = axis_tracking_hessian(self.axis, gain, cfg.q_position, cfg.q_velocity, cfg.r)  # both axes'
        consistency = cfg.plan_consistency > 0.0
        if consistency:
            h_ax = h_ax + axis_tracking_hessian(self.axis, gain, cfg.plan_consistency, 0.0, 0.0)
        for axis in range(2):
            sl = slice(axis * hc, (axis + 1) * hc)
            f_ax = axis_tracking_linear(
                self.axis, gain, free_p[:, axis] - ref_p[:, axis], free_v[:, axis] - ref_v[:, axis],
                cfg.q_position, cfg.q_velocity,
            )
            if consistency:
                f_ax = f_ax + axis_tracking_linear(
                    self.axis, gain, free_p[:, axis] - previous[:, axis], self._zeros_hp, cfg.plan_consistency, 0.0
                )
            hess[sl, sl] = h_ax
            lin[sl] = f_ax
        slack = self._slack_idx
        hess[slack, slack] = self._slack_h
        lin[slack] = self._slack_f
        return hess, lin

    def _halfspace_rows(
        self, hs: HalfSpaces, gain: float, free_p: np.ndarray, free_v: np.ndarray, z_plan: np.ndarray,
        rows: np.ndarray, lower: np.ndarray,
    ) -> None:
        """Rows A x >= lower for half-spaces n^T (p(h) + lead v(h)) >= offset, in the decision
        vector, written into ``rows`` (len(hs), n), zeroed, and ``lower`` (len(hs),)."""
        halfspace_rows(hs.step, hs.normal, hs.offset, hs.kind, hs.lead, float(gain), self.axis.sp, self.axis.sv,
                       free_p, free_v, z_plan, self._slack_w, self._slack_c, rows, lower)

    def _speed_constants(self, hp: int) -> tuple | None:
        """The speed rows' constant parts (see :meth:`_speed_rows`): directions, steps, sv rows."""
        if self.cfg.max_speed is None:
            return None
        steps = np.unique([self.hc, hp]) - 1
        d = np.repeat(SPEED_DIRECTIONS, steps.size, axis=0)  # (8 m, 2)
        h = np.tile(steps, SPEED_DIRECTIONS.shape[0])
        return d, h, self.axis.sv[h], float(-self.cfg.max_speed * np.cos(np.pi / 8))

    def _speed_rows(self, gain: float, free_v: np.ndarray, rows: np.ndarray, lower: np.ndarray) -> None:
        """Rows A x >= lower for the speed bound: the planned horizontal velocity stays in the
        octagon inscribed in the circle |v| <= v_max, -d_j^T v(h) + s_speed >= -v_max cos(pi/8).
        After the last move (h >= Hc) the input is constant, so v(h) is affine in h once the
        attitude lag has settled and its largest norm is at an end: rows at h = Hc and h = Hp.
        Always present, so that a plan never needs to brake abruptly when it comes near v_max
        (which would cross the separating planes built from the previous plans).
        Written into ``rows`` (zeroed) and ``lower``, as many as :meth:`_n_speed_rows`."""
        if self._speed is None:
            return
        d, h, sv_h, bound = self._speed
        speed_rows(float(gain), d, h, sv_h, bound, free_v, 2 * self.hc + SPEED, rows, lower)

    def _n_speed_rows(self) -> int:
        return 0 if self._speed is None else self._speed[1].size

    def _plan(self, x: np.ndarray, gain, free_p, free_v, z_plan) -> tuple[np.ndarray, np.ndarray]:
        hc = self.hc
        moves = x[: 2 * hc].reshape(2, hc).T.copy()  # (Hc, 2), C order as column_stack made it
        pos = np.empty((free_p.shape[0], 3))
        pos[:, :2] = free_p + gain * self.axis.sp @ moves
        pos[:, 2] = z_plan
        vel = free_v + gain * self.axis.sv @ moves
        return pos, vel

    # -- the step -------------------------------------------------------------------------
    def update(
        self,
        pos_xy: np.ndarray,
        vel_xy: np.ndarray,
        thrust: float,
        u_prev: np.ndarray,
        ref_p: np.ndarray,
        ref_v: np.ndarray,
        z_plan: np.ndarray,
        keepouts: KeepOuts,
        halfspaces: HalfSpaces,
        around: np.ndarray,
        u_measured: np.ndarray | None = None,
        input_bound: float | None = None,
    ) -> MPCOutcome:
        """Solve (16)-(18) with avoidance rows at step k.

        Args:
            pos_xy, vel_xy: (2,) measured inertial position (m) and velocity (m/s).
            thrust: f_t(k) from the altitude MPC, N (adaptive B_k).
            u_prev: (2,) [u_x, u_y](k-1).
            ref_p, ref_v: (Hp, 2) references at k+1..k+Hp.
            z_plan: (Hp,) own altitude plan at k+1..k+Hp (from the altitude MPC), m.
            keepouts: spheres to avoid (linearised here, or exact in SLSQP mode).
            halfspaces: half-spaces already linear (e.g. the safe formulation's planes).
            around: (Hp, 3) linearisation points (own previous plan, shifted).
            u_measured: (2,) [u_x, u_y] realised by the measured attitude (11a-b); used by the
                attitude-lag model (defaults to u_prev).
            input_bound: |u| bound for this step (default: the configured one). When u_prev lies
                outside it (the bound shrank), the rows let u return at the fastest rate allowed.
        """
        cfg, hc = self.cfg, self.hc
        gain = -self.ts * thrust / self.vehicle.mass  # B_k of (14)-(15)
        u_meas = u_prev if u_measured is None else u_measured
        hp = self.axis.hp
        free_p, free_v = np.empty((hp, 2)), np.empty((hp, 2))
        for a in range(2):
            free_p[:, a], free_v[:, a] = self.axis.free_response(pos_xy[a], vel_xy[a], u_prev[a], gain, 0.0, u_meas[a])
        hess, lin = self._cost(gain, free_p, free_v, ref_p, ref_v, around[:, :2])
        bound = cfg.input_bound if input_bound is None else input_bound
        n_in, n_speed = 2 * hc, self._n_speed_rows()
        u_col = np.asarray(u_prev)[:, None]  # (2, 1): both axes' input rows at once
        in_lower = (np.minimum(-bound, u_col + self._reach) - u_col).ravel()
        in_upper = (np.maximum(bound, u_col - self._reach) - u_col).ravel()
        speed_rows, speed_lower = np.zeros((n_speed, self.n)), np.empty(n_speed)
        self._speed_rows(gain, free_v, speed_rows, speed_lower)

        def make_qp(hs: HalfSpaces) -> QuadraticProgram:
            """Rows: input (cumulative moves), half-spaces, speed; written straight into the QP's arrays."""
            m = n_in + len(hs)
            total = m + n_speed
            a, lower, upper = np.zeros((total, self.n)), np.empty(total), np.empty(total)
            a[:n_in], lower[:n_in], upper[:n_in] = self._input_rows, in_lower, in_upper
            self._halfspace_rows(hs, gain, free_p, free_v, z_plan, a[n_in:m], lower[n_in:m])
            a[m:], lower[m:], upper[n_in:] = speed_rows, speed_lower, np.inf
            return QuadraticProgram(hess, lin, self._lb, self._ub, a, lower, upper, self._no_eq_rows(total))

        t0 = time.perf_counter()
        iterations, plan = 0, None
        if self.nonconvex:
            sol_x, status = self._solve_nonconvex(make_qp(halfspaces), keepouts, gain, free_p, free_v, z_plan)
        else:
            passes = 1 + (self.avoid.relinearizations if len(keepouts) else 0)
            status = QPStatus.OPTIMAL
            sol_x = None
            for i in range(passes):
                hs = HalfSpaces.concat([halfspaces, linearize(keepouts, around)])
                sol = self.solver.solve(make_qp(hs))
                iterations += sol.iterations
                if i == 0:
                    status = sol.status
                if sol.status is not QPStatus.OPTIMAL:
                    break
                sol_x = sol.x
                plan = self._plan(sol_x, gain, free_p, free_v, z_plan)
                around = plan[0]
        elapsed = time.perf_counter() - t0

        fallback = Fallback.NONE
        if sol_x is None:
            fallback, sol_x = Fallback.HOLD, np.zeros(self.n)
        if plan is None:  # SLSQP, or no optimal pass: the plan of the final decision
            plan = self._plan(sol_x, gain, free_p, free_v, z_plan)
        self._prev_x = sol_x
        positions, velocities = plan
        lim = max(bound, float(np.abs(u_prev).max()))
        u = np.minimum(np.maximum(u_prev + np.array([sol_x[0], sol_x[hc]]), -lim), lim)  # np.clip
        return MPCOutcome(
            u=u, moves=sol_x[: 2 * hc], positions=positions, velocities=velocities,
            status=status, fallback=fallback, solve_time=elapsed, iterations=iterations,
            slack=float(max(sol_x[2 * hc + Kind.AGENT], sol_x[2 * hc + Kind.OBSTACLE], sol_x[2 * hc + NEAR], 0.0)),
            near_slack=float(max(sol_x[2 * hc + NEAR], 0.0)),
        )

    def _no_eq_rows(self, m: int) -> np.ndarray:
        """All-False equality flags for m rows (shared, read-only)."""
        eq = self._no_eq.get(m)
        if eq is None:
            eq = self._no_eq[m] = np.zeros(m, dtype=bool)
            eq.setflags(write=False)
        return eq

    def _solve_nonconvex(
        self, qp: QuadraticProgram, keepouts: KeepOuts, gain, free_p, free_v, z_plan
    ) -> tuple[np.ndarray | None, QPStatus]:
        """The OCP with true distances |p(h) - c| >= d - s (SLSQP), warm-started from the last plan."""
        hc = self.hc
        x0 = np.zeros(self.n)
        x0[: hc - 1] = self._prev_x[1:hc]
        x0[hc : 2 * hc - 1] = self._prev_x[hc + 1 : 2 * hc]
        x0 = np.clip(x0, qp.lb, qp.ub)
        cons = qp_constraints(qp)
        if len(keepouts):
            h = keepouts.step - 1
            sens = gain * self.axis.sp[h]
            slack_col = self._slack_column(keepouts.step, keepouts.kind)

            def dist(x: np.ndarray) -> np.ndarray:
                pos, _ = self._plan(x, gain, free_p, free_v, z_plan)
                return keepout_distances(keepouts, pos) + x[slack_col]

            def dist_jac(x: np.ndarray) -> np.ndarray:
                pos, _ = self._plan(x, gain, free_p, free_v, z_plan)
                diff = pos[h] - keepouts.center
                norm = np.maximum(np.linalg.norm(diff, axis=1, keepdims=True), 1e-9)
                unit = diff / norm
                jac = np.zeros((len(keepouts), self.n))
                jac[:, :hc] = unit[:, :1] * sens
                jac[:, hc : 2 * hc] = unit[:, 1:2] * sens
                jac[np.arange(len(keepouts)), slack_col] = 1.0
                return jac

            cons.append({"type": "ineq", "fun": dist, "jac": dist_jac})
        res = slsqp_minimize(qp, x0, cons, 1e-12, 200)
        x = np.asarray(res.x, dtype=float)
        if not np.all(np.isfinite(x)):
            return None, QPStatus.FAILED
        ok = bool(res.success)
        # SLSQP can stop short of its tolerance; accept a feasible iterate, count it as failed.
        feasible = qp.violation(x) < 1e-6 and (not len(keepouts) or np.all(
            keepout_distances(keepouts, self._plan(x, gain, free_p, free_v, z_plan)[0])
            + x[self._slack_column(keepouts.step, keepouts.kind)] > -1e-6))
        if not feasible:
            return None, QPStatus.FAILED
        return x, (QPStatus.OPTIMAL if ok else QPStatus.FAILED)
