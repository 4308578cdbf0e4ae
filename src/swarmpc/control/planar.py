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

The MPC holds the problem's constants; :meth:`PlanarMPC.update` is the reference step's x-y
solve through the solver object (:mod:`.reference_step`): a convex solver takes the keep-out
spheres linearised around the previous plan, re-linearised ``relinearizations`` times around the
new one, and SLSQP the nonconvex OCP with true distances (the paper's SQP). In the safe
formulation there are no keep-outs: SLSQP then solves the same QP as DAQP. With DAQP the agent's
compiled step (:func:`~swarmpc.kernels.cascade.cascade_step`) builds and solves the same problems
from these constants.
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
from ..kernels import mpc_step as compiled_mpc
from ..kernels import packed
from ..kernels.planar_rows import (PlanarConstants, planar_constants, planar_input, planar_plan, planar_qp,
                                   slack_tables)
from ..kernels.tracking import cumulative_rows

SLACK_CAP = 1e3  # m: upper bound on each slack (keeps the QP bounded)
N_SLACK = 5  # s_agent, s_obstacle, s_braking (by Kind), s_speed, s_near
SPEED = 3  # index of the speed-bound slack among the slacks
NEAR = 4  # index of the near slack among the slacks
NEAR_STEPS = 5  # rows at h <= NEAR_STEPS use the near slack
NEAR_FACTOR = 1e3  # near slack penalty / far slack penalty
BRAKING_FACTOR = 1.0  # braking slack penalty / far slack penalty
FAR_SLACK_POWER = 2  # far rows get (h / Hp)^FAR_SLACK_POWER of their slack
SPEED_DIRECTIONS = np.array([[np.cos(a), np.sin(a)] for a in np.arange(8) * np.pi / 4])  # octagon


class PlanarMPC(compiled_mpc.CompiledStepOwner):
    """Joint x-y LAMPC of one agent."""

    step_class = compiled_mpc.PlanarStep

    def __init__(
        self, config: PlanarMPCConfig, avoidance: AvoidanceConfig, ts: float, vehicle: Vehicle, solver,
        sources: tuple[int, ...] = (),
    ) -> None:
        """``sources``: per row :class:`Kind`, how many things a half-space's ``source`` can name
        (agents; obstacles; two rows per obstacle): the warm start then keys rows by (kind,
        source, step), see :func:`.planar_rows.planar_qp`; empty: by index."""
        self.cfg = config
        self.avoid = avoidance
        self.ts = ts
        self.vehicle = vehicle
        self.nonconvex = isinstance(solver, SLSQPSolver)
        self.graded = avoidance.formulation is Formulation.SAFE  # graded far slack (safe formulation)
        hc = config.control_horizon
        self.hc = hc
        self.n = 2 * hc + N_SLACK
        lag = float(np.exp(-ts / config.attitude_lag)) if config.attitude_lag > 0 else 0.0
        self.axis = CondensedAxis(ts, config.prediction_horizon, hc, lag)
        self._cum = cumulative_rows(hc)  # input rows: u(k+i) - u(k-1) per axis
        self._lb = np.concatenate((np.full(2 * hc, -config.delta_bound), np.zeros(N_SLACK)))
        self._ub = np.concatenate((np.full(2 * hc, config.delta_bound), np.full(N_SLACK, SLACK_CAP)))
        self._prev_x = np.zeros(self.n)
        self.slack_at = (2 * hc + int(Kind.AGENT), 2 * hc + int(Kind.OBSTACLE), 2 * hc + NEAR)  # in x: planar_input's
        # constant per MPC, computed once (the same values as the per-step expressions they replace)
        w2, w1 = avoidance.slack_weight, avoidance.slack_linear_weight
        scale = np.array([1.0, 1.0, BRAKING_FACTOR, 1.0, NEAR_FACTOR])
        self._slack_h, self._slack_f = 2.0 * w2 * scale, w1 * scale
        self._response = self.axis.response_constants()
        self._gram = self.axis.weighted_gram(config.q_position, config.q_velocity)
        self._gram_c = self.axis.weighted_gram(config.plan_consistency, 0.0)
        self._reach = config.delta_bound * np.arange(1, hc + 1)  # fastest return after i+1 moves
        self._speed = self._speed_constants(config.prediction_horizon)
        self._slack_w, self._slack_c = slack_tables(self._slack_weight, self._slack_column, config.prediction_horizon,
                                                    len(Kind))
        self._no_eq: dict[int, np.ndarray] = {}  # number of rows -> all-False eq flags (read-only)
        d, h, sv_h, v_bound = self._speed
        count, base = self._key_layout(sources, config.prediction_horizon)
        consts = PlanarConstants(
            *self._response, sp=self.axis.sp, sv=self.axis.sv, gram=self._gram, gram_c=self._gram_c,
            q1=config.q_position, q2=config.q_velocity, r=config.r, qc=config.plan_consistency, slack_h=self._slack_h,
            slack_f=self._slack_f, cum=self._cum, reach=self._reach, slack_w=self._slack_w, slack_c=self._slack_c,
            spd_d=d, spd_h=h, spd_sv=sv_h, spd_bound=v_bound, spd_col=2 * hc + SPEED, lb=self._lb, ub=self._ub,
            src_count=count, src_base=base, move_bound=config.delta_bound)
        self._consts = packed.pack_checked(consts, planar_constants)  # planar_qp's
        self.n_keys_by_source = (2 * hc + int(count.sum()) * (config.prediction_horizon + 1) + h.size
                                 if count.size else 0)
        self.solver = solver  # last: also sets self._compiled (CompiledStepOwner)

    @staticmethod
    def _key_layout(sources: tuple[int, ...], hp: int) -> tuple[np.ndarray, np.ndarray]:
        """How many sources each kind of row has, and the first key of each kind's rows."""
        count = np.array(sources, dtype=np.int64).reshape(-1)
        return count, (np.cumsum(count) - count) * (hp + 1)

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
        """Decision-vector column of each row's slack: near rows share one, far rows one per kind;
        with ``[avoidance] crossing_rule`` the agent rows at h = Hp (the terminal braking rows of
        the separating planes) take the braking slack: one that cannot be met must not loosen the far
        keep-out rows (each slack relaxes every row of its kind at once)."""
        terminal = ((step == self.cfg.prediction_horizon) & (kind == Kind.AGENT) & self.graded
                    & self.avoid.crossing_rule)
        kind = np.where(terminal, int(Kind.BRAKING), kind)
        return np.where((step <= NEAR_STEPS) & (kind != Kind.BRAKING), 2 * self.hc + NEAR, 2 * self.hc + kind)

    def _speed_constants(self, hp: int) -> tuple:
        """The speed rows' constant parts: directions (m, 2), steps h (m,), sv[h] (m, Hc), the
        bound -v_max cos(pi/8); no rows (m = 0) without a speed bound. The rows keep the planned
        horizontal velocity in the octagon inscribed in |v| <= v_max,
        -d_j^T v(h) + s_speed >= -v_max cos(pi/8), at h = Hc and h = Hp: after the last move the
        input is constant, so v(h) is affine in h once the attitude lag has settled and its largest
        norm is at an end. Always present, so that a plan never needs to brake abruptly when it
        comes near v_max (which would cross the separating planes built from the previous plans)."""
        if self.cfg.max_speed is None:
            return np.zeros((0, 2)), np.zeros(0, dtype=np.int64), np.zeros((0, self.hc)), 0.0
        steps = np.unique([self.hc, hp]) - 1
        d = np.repeat(SPEED_DIRECTIONS, steps.size, axis=0)  # (8 m, 2)
        h = np.tile(steps, SPEED_DIRECTIONS.shape[0]).astype(np.int64)
        return d, h, np.ascontiguousarray(self.axis.sv[h]), float(-self.cfg.max_speed * np.cos(np.pi / 8))

    def _n_speed_rows(self) -> int:
        return self._speed[1].size

    def rows_before_presolve(self, n_halfspaces: int) -> int:
        """The QP's rows with ``n_halfspaces`` half-spaces, before the presolve leaves any out:
        input rows (2 Hc), the half-spaces, the speed rows."""
        return 2 * self.hc + n_halfspaces + self._n_speed_rows()

    def _assemble(self, hs: HalfSpaces, gain: float, bound: float, pos_xy, vel_xy, u_prev, u_meas, ref_p, ref_v,
                  z_plan, previous) -> tuple[QuadraticProgram, np.ndarray, np.ndarray]:
        """The QP (16)-(18) with the rows of ``hs``, and the free responses (Hp, 2) it was built on.

        Rows: input (cumulative moves), half-spaces, speed; one compiled call
        (:func:`~.planar_rows.planar_qp`) fills them, the cost and the free responses, and drops
        the rows the bounds on x already imply (they cannot be active: the optimum is the same)."""
        n = self.n
        total = self.rows_before_presolve(len(hs))
        hess, lin, a = np.empty((n, n)), np.empty(n), np.empty((total, n))  # a: the kernel zeroes the rows it uses
        lower, upper, keys = np.empty(total), np.empty(total), np.empty(total, dtype=np.int64)
        hp = self.axis.hp
        free_p, free_v = np.empty((hp, 2)), np.empty((hp, 2))
        step_args = self._step_args(pos_xy, vel_xy, u_prev, u_meas, gain, bound, ref_p, ref_v, previous, z_plan, hs)
        m, n_keys = planar_qp(*step_args, self._consts, hess, lin, a, lower, upper, keys, free_p, free_v)
        assert m >= 0  # room for every row
        qp = QuadraticProgram(hess, lin, self._lb, self._ub, a[:m], lower[:m], upper[:m], self._no_eq_rows(m),
                              keys[:m], n_keys)
        return qp, free_p, free_v

    @staticmethod
    def _step_args(pos_xy, vel_xy, u_prev, u_meas, gain, bound, ref_p, ref_v, previous, z_plan, hs: HalfSpaces):
        """planar_qp's arguments that change from step to step, as it takes them."""
        return (np.asarray(pos_xy, dtype=float), np.asarray(vel_xy, dtype=float), np.asarray(u_prev, dtype=float),
                np.asarray(u_meas, dtype=float), float(gain), float(bound), ref_p, ref_v, previous, z_plan,
                hs.step, hs.normal, hs.offset, hs.kind, hs.lead, hs.source)

    def _plan(self, x: np.ndarray, gain, free_p, free_v, z_plan) -> tuple[np.ndarray, np.ndarray]:
        """Positions (Hp, 3) and velocities (Hp, 2) of decision x."""
        return planar_plan(np.ascontiguousarray(x, dtype=float), float(gain), self.axis.sp, self.axis.sv,
                           free_p, free_v, z_plan)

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
        cfg = self.cfg
        gain = -self.ts * thrust / self.vehicle.mass  # B_k of (14)-(15)
        u_meas = u_prev if u_measured is None else u_measured
        bound = cfg.input_bound if input_bound is None else input_bound
        z_plan = np.ascontiguousarray(z_plan, dtype=float)
        previous = np.ascontiguousarray(around, dtype=float)  # the kernel reads its x and y columns (no copy)

        def solve(hs: HalfSpaces):
            """One QP pass: x, status, iterations, plan (None unless optimal), free responses."""
            qp, free_p, free_v = self._assemble(hs, gain, bound, pos_xy, vel_xy, u_prev, u_meas, ref_p, ref_v, z_plan,
                                                previous)
            sol = self.solver.solve(qp)
            optimal = sol.status is QPStatus.OPTIMAL
            return (sol.x, sol.status, sol.iterations, self._plan(sol.x, gain, free_p, free_v, z_plan) if optimal
                    else None, free_p, free_v)

        t0 = time.perf_counter()
        iterations, plan = 0, None
        if self.nonconvex:
            qp, free_p, free_v = self._assemble(halfspaces, gain, bound, pos_xy, vel_xy, u_prev, u_meas, ref_p, ref_v,
                                                z_plan, previous)
            sol_x, status = self._solve_nonconvex(qp, keepouts, gain, free_p, free_v, z_plan)
        else:
            passes = 1 + (self.avoid.relinearizations if len(keepouts) else 0)
            status = QPStatus.OPTIMAL
            sol_x = None
            for i in range(passes):
                hs = HalfSpaces.concat([halfspaces, linearize(keepouts, around)]) if len(keepouts) else halfspaces
                x, pass_status, its, pass_plan, free_p, free_v = solve(hs)  # the same free responses in every pass
                iterations += its
                if i == 0:
                    status = pass_status
                if pass_status is not QPStatus.OPTIMAL:
                    break
                sol_x, plan = x, pass_plan
                around = plan[0]
        return self.outcome(sol_x, status, iterations, plan, free_p, free_v, z_plan, gain, u_prev, bound,
                            time.perf_counter() - t0)

    def outcome(self, sol_x, status, iterations, plan, free_p, free_v, z_plan, gain, u_prev, bound,
                elapsed) -> MPCOutcome:
        """The step's result from its solution ``sol_x`` (None: none usable, the inputs are held)
        and ``plan`` (None: to be computed from ``sol_x``): u(k) = u(k-1) + Δu(k) within the bound
        (or back towards it at the allowed rate), and the slacks used."""
        hc = self.hc
        fallback = Fallback.NONE
        if sol_x is None:
            fallback, sol_x = Fallback.HOLD, np.zeros(self.n)
        if plan is None:  # SLSQP, or no optimal pass: the plan of the final decision
            plan = self._plan(sol_x, gain, free_p, free_v, z_plan)
        self._prev_x = sol_x
        positions, velocities = plan
        u = np.empty(2)
        slack, near = planar_input(u_prev, np.ascontiguousarray(sol_x, dtype=float), hc, float(bound), self.slack_at, u)
        return MPCOutcome(u, sol_x[: 2 * hc], positions, velocities, status, fallback, elapsed, iterations, slack, near)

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
        res = slsqp_minimize(qp, x0, cons, 1e-12, 200, polish=not len(keepouts))  # convex: polished to the optimum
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
