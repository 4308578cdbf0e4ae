"""The agent's step (:meth:`~.agent.AgentController.update`) in one compiled call, for its usual
case: the safe formulation with no obstacle sensed, both MPCs on DAQP's C path.

:func:`cascade_step` runs what :meth:`~.agent.AgentController.update` runs, in the same order
on the same data, through the same compiled code: the separating planes
(:func:`~swarmpc.coordination.compiled.separating_rows`), the altitude step's arguments and the
step (:func:`~.compiled_mpc.altitude_step`), the thrust, the x-y inputs, the altitude plan
fitted to the x-y horizon and the linearisation points, the tangent planes of the neighbours
sensed but not covered by a separating plane (:func:`~swarmpc.coordination.compiled.sensed_rows`,
as ``avoidance.sensed_planes``), the x-y step (:func:`~.compiled_mpc.planar_step`), the x-y
input and slacks (:func:`~.planar_rows.planar_input`), the input applied and the set-point
(:mod:`.setpoints`), and the new plan, written where its message is made. So the result is the
same bit for bit (``tests/test_cascade.py``). What is left in Python is stacking the received
plans and making the outcome and command objects, from views of one output buffer: a numba
call pays ~0.35 µs for each array it returns, ~0.1 µs for each it is passed
(``benchmarks/call_cost.py``).

Any other step (an obstacle in range, no plan received or none of the own plans they pair
with, another solver or formulation, a failed agent) takes the Python path.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types

from ..coordination.avoidance import (CENTRED, MAX_PLAN_AGE, PLANE_FIRST_STEP, _sensed_layout, covered_by,
                                      stacked_plans, tight_steps)
from ..coordination.compiled import plane_layout, separating_rows
from ..coordination.safe_rows import safe_rows, stacked_obstacles
from ..coordination.messages import plan_buffer
from ..dynamics.state import POS, S
from ..scenario.schema import Formulation
from . import altitude_rows, daqp_c, planar_rows
from .altitude import Fallback, MPCOutcome
from .compiled_mpc import _optimal, altitude_step, planar_step, row_buffers
from .planar_rows import planar_plan_into
from .qp_problem import STATUS_BY_CODE, QPStatus, status_code
from .setpoints import attitude_setpoint, from_hover_units, virtual_from_attitude

_clock_gettime = types.ExternalFunction("clock_gettime", types.int32(types.int32, types.voidptr))
_MONOTONIC = 1  # CLOCK_MONOTONIC (Linux), as time.perf_counter
_Z, _PHI, _THETA, _PSI = int(S.Z), int(S.PHI), int(S.THETA), int(S.PSI)
_P0, _P1 = POS.start, POS.stop  # x, y, z


@njit(cache=True)
def _now(buf):
    _clock_gettime(_MONOTONIC, buf.ctypes)
    return buf[0] + 1e-9 * buf[1]


@njit(cache=True)
def out_layout(hc_z, hp_z, n, hp):
    """Where :func:`cascade_step` writes into its ``out`` buffer: the offsets of the altitude moves
    (Hc_z,), its positions and velocities (Hp_z,), the x-y decision x (n,), the x-y velocities
    (Hp, 2), f_t(k) (1,), the x-y input u(k) (2,), the input applied (2,) and the attitude
    set-point (3,), then the buffer's size."""
    o_apos = hc_z
    o_avel = o_apos + hp_z
    o_x = o_avel + hp_z
    o_pvel = o_x + n
    o_thrust = o_pvel + 2 * hp
    o_u = o_thrust + 1
    o_applied = o_u + 2
    o_set = o_applied + 2
    return 0, o_apos, o_avel, o_x, o_pvel, o_thrust, o_u, o_applied, o_set, o_set + 3


@njit(cache=True)
def cascade_step(planes, plane_consts, alt_consts, alt_scratch, alt_slot, agent_consts, state, vel, thrust_prev, plan,
                 ref_p, ref_v, u_prev, pl_fixed, slack_at, ws, out, buffer, clock):
    """The step of :meth:`~.agent.AgentController.update` in the safe formulation (module docstring).

    ``planes``: what the rows are made from this step: :func:`~swarmpc.coordination.compiled.
    separating_rows`' plans (the received ones stacked, the own ones, the own id, the step), the
    sensed vehicles (ids, positions, velocities, radius) and the sensed obstacles
    (:func:`~swarmpc.coordination.safe_rows.stacked_obstacles`); ``plane_consts``: what does not
    change (the planes' and :func:`~swarmpc.coordination.safe_rows.safe_rows`' constants, the
    tables in one array); ``alt_consts``,
    ``alt_scratch``: :func:`~.compiled_mpc.altitude_step`'s constants and buffer, its DAQP
    workspace being ``ws`` (the x-y MPC's: one solver) with the altitude's warm-start slot
    ``alt_slot``; ``agent_consts``: -Ts/m, the thrust bounds (10f), Ts, m, whether thrust
    compensation is on, the hover thrust and the input bound; ``state``, ``vel``: the measured
    state (12,) and v_I (3,); ``thrust_prev``: f_t(k-1); ``plan``: the own previous plan (Hp+1, 3);
    ``ref_p``/``ref_v``: the references at k+1.. (rows, 3); ``u_prev``: the x-y MPC's u(k-1);
    ``pl_fixed``: :func:`~.compiled_mpc.planar_step`'s constants and buffers; ``slack_at``:
    :func:`~.planar_rows.planar_input`'s.

    Writes the step's vectors into ``out`` (:func:`out_layout`, then which received plans the
    planes used, 1 or 0 each) and the agent's new plan into ``buffer`` (Hp+3, 3) at rows 2..
    (:func:`~swarmpc.coordination.messages.plan_buffer`). Returns (the number of plans used, of
    sensed vehicles not covered by them (their tangent planes added), the altitude step's status
    codes (:func:`~.qp_problem.status_code`: first, last solve), solves, iterations and DAQP
    time, the x-y step's status code, iterations and DAQP time, f_t(k), the slack and near slack
    used, the rows the x-y buffer was grown to or 0, and the seconds taken by the planes, the
    altitude MPC and the x-y MPC)."""
    t0 = _now(clock)
    others, mine, me, step, sensed, sensed_p, sensed_v, sensed_r, obstacles = planes
    first, max_age, tables, a_max, dev_ts, cap, radius, eps_end, braking, decel, jerk, lag, centred = plane_consts
    beta_scale, thrust_lower, thrust_upper, ts, mass, compensate, hover, input_bound = agent_consts
    hp = plan.shape[0] - 1
    e = hp - first  # tables: eps(h) of the planes (h = first+1..Hp), then h ts, eps(h) and the drift of the
    # sensed vehicles and eps(h) of the obstacles (h = 1..Hp)
    eps, s_times, s_eps = tables[:e], tables[e:e + hp], tables[e + hp:e + 2 * hp]
    s_drift, o_eps = tables[e + 2 * hp:e + 3 * hp], tables[e + 3 * hp:]
    row_consts = (radius, ts, s_times, s_eps, s_drift, o_eps, eps_end, braking, decel, jerk, lag, centred)
    used, count, normal, offset = separating_rows(others, mine, me, step, hp, first, max_age, eps, a_max, dev_ts, cap)
    hs_step, hs_kind, hs_lead, hs_source, unplanned = plane_layout(others, used, first + 1, hp, sensed)
    t1 = _now(clock)
    # the altitude MPC (AltitudeMPC.gain, step_args and update), its moves zero and its plan the
    # held thrust's when it fails, and its thrust (AltitudeMPC.outcome)
    alt_c = altitude_rows.altitude_constants(*alt_consts)
    hp_z, hc_z = alt_c[altitude_rows.SP].shape
    pl_c = planar_rows.planar_constants(*pl_fixed[0])
    sp_xy, sv_xy = pl_c[planar_rows.SP], pl_c[planar_rows.SV]
    hc, n = sp_xy.shape[1], pl_c[planar_rows.LB].shape[0]
    o_moves, o_apos, o_avel, o_x, o_pvel, o_thrust, o_u, o_applied, o_set, o_used = out_layout(hc_z, hp_z, n, hp)
    moves, a_pos, a_vel = out[o_moves:o_apos], out[o_apos:o_avel], out[o_avel:o_x]
    phi, theta, psi = state[_PHI], state[_THETA], state[_PSI]
    beta = altitude_rows.adaptive_gain(beta_scale, phi, theta)
    alt_args = (state[_Z], vel[2], thrust_prev, beta, ref_p[:hp_z, 2], ref_v[:hp_z, 2], thrust_lower - thrust_prev,
                thrust_upper - thrust_prev)
    alt_ws = ws[:daqp_c.WS_SLOT] + alt_slot
    flag0, finite0, flag, finite, solves, iters_a, c_alt = altitude_step(alt_args, alt_consts, beta, alt_scratch,
                                                                         alt_ws, moves, a_pos, a_vel)
    thrust = altitude_rows.clipped_thrust(thrust_prev, moves[0], thrust_lower, thrust_upper)
    out[o_thrust] = thrust
    t2 = _now(clock)
    # the x-y MPC (AgentController._planar_inputs, _fit_horizon, _linearization_points, PlanarMPC.update)
    rx, ry = virtual_from_attitude(phi, theta, psi)
    u_meas = np.empty(2)
    scale = thrust_prev / hover if compensate else 1.0  # (x 1.0 is exact: the Python path's bits)
    u_meas[0], u_meas[1] = rx * scale, ry * scale
    z_plan = np.empty(hp)
    for i in range(hp):
        z_plan[i] = a_pos[i] if i < hp_z else a_pos[hp_z - 1]
    around = np.empty((hp, 3))
    around[:-1] = plan[2:]
    around[-1] = plan[-1]
    around[:, 2] = z_plan
    gain_thrust = hover if compensate else thrust
    gain = -ts * gain_thrust / mass
    bound = input_bound * thrust / hover if compensate else input_bound
    hs = (hs_step, normal, offset, hs_kind, hs_lead, hs_source)  # the rows, in HalfSpaces' field order
    n_unplanned, n_sensed_rows, n_obstacle_rows = 0, 0, 0
    for i in range(unplanned.shape[0]):
        n_unplanned += unplanned[i]
    t_sensed = 0.0  # (counted with the planes)
    if n_unplanned or obstacles.shape[0]:  # the obstacles' and the unheard vehicles' planes, the braking rows
        hs, n_sensed_rows, n_obstacle_rows = safe_rows(hs, unplanned, sensed, sensed_p, sensed_v, sensed_r, obstacles,
                                                       around, plan[-3:], row_consts)
        t_sensed = _now(clock) - t2
    args = (state[_P0:_P0 + 2], vel[0:2], u_prev, u_meas, gain, bound, ref_p[:hp, :2], ref_v[:hp, :2], around,
            z_plan) + hs
    x, pos, pvel = out[o_x:o_pvel], buffer[3:], out[o_pvel:o_thrust].reshape((hp, 2))
    flag_p, iters_p, c_pl, finite_p, needed = planar_step(args, gain, z_plan, ws, x, pos, pvel, *pl_fixed)
    grown = 0
    if needed:  # as PlanarStep.solve: room for the rows kept (the caller keeps the larger buffers)
        grown = max(2 * needed, 64)
        flag_p, iters_p, c_pl, finite_p, needed = planar_step(args, gain, z_plan, ws, x, pos, pvel, pl_fixed[0],
                                                              pl_fixed[1], *row_buffers(grown, n))
    if not _optimal(flag_p, finite_p):  # as PlanarMPC.outcome: the inputs held, the plan of no moves
        x[:] = 0.0
        free_p, free_v = planar_rows.scratch_views(pl_fixed[1], n, hp)[2:]
        planar_plan_into(x, gain, sp_xy, sv_xy, free_p, free_v, z_plan, pos, pvel)
    u = out[o_u:o_applied]
    slack, near = planar_rows.planar_input(u_prev, x, hc, bound, slack_at, u)
    # the command (AgentController._command): the input applied, the set-point, the plan
    a0, a1 = from_hover_units(u[0], u[1], hover, thrust, input_bound) if compensate else (u[0], u[1])
    out[o_applied], out[o_applied + 1] = a0, a1
    out[o_set], out[o_set + 1] = attitude_setpoint(a0, a1, psi)
    out[o_set + 2] = 0.0  # psi_d = 0 (paper, Sec. IV-A)
    buffer[2] = state[_P0:_P1]
    t3 = _now(clock)
    for a in range(used.shape[0]):
        out[o_used + a] = 1.0 if used[a] else 0.0
    return (count, n_sensed_rows, n_obstacle_rows, status_code(flag0, finite0), status_code(flag, finite), solves,
            iters_a, c_alt, status_code(flag_p, finite_p), iters_p, c_pl, thrust, slack, near, grown,
            t1 - t0 + t_sensed, t2 - t1, t3 - t2 - t_sensed)


class Cascade:
    """:func:`cascade_step` for one agent: whether and how its step can take it."""

    def __init__(self, agent) -> None:
        self.agent = agent
        self.clock = np.zeros(2, dtype=np.int64)
        alt, pl = agent.altitude, agent.planar
        dev, cfg, vehicle, tight, hp, braking = (agent.deviation, agent.scenario.planar_mpc, agent.vehicle,
                                                 agent.tightening, agent.hp, agent.braking)
        self.rows_per_plan = hp - PLANE_FIRST_STEP + 1
        sensed = _sensed_layout(hp, agent.ts, tight, dev)  # sensed_planes'
        # one array (numba converts each array argument on every call): eps(h) of the planes, the sensed
        # vehicles' tables, eps(h) of the obstacles
        tables = np.concatenate((tight_steps(tight, PLANE_FIRST_STEP, hp), *sensed, tight_steps(tight, 1, hp)))
        self.plane_consts = (PLANE_FIRST_STEP - 1, MAX_PLAN_AGE, tables, dev.a_max, dev.ts, dev.cap, vehicle.radius,
                             float(tight_steps(tight, hp, hp)[0]), agent.scenario.avoidance.braking_rows,
                             braking.decel, braking.jerk, braking.lag, CENTRED)  # constant per agent (safe_rows')
        compensate = cfg.thrust_compensation
        self.agent_consts = (alt._beta_scale, float(alt._thrust_lower), float(alt._thrust_bound), agent.ts,
                             vehicle.mass, compensate, vehicle.hover_thrust, float(cfg.input_bound))
        o = out_layout(alt.hc, agent.hp_z, pl.n, hp)
        self.size = o[-1]
        # out's views: altitude moves, positions, velocities, thrust; x, x-y moves, velocities, u, applied, set-point
        self.views = (slice(o[0], o[1]), slice(o[1], o[2]), slice(o[2], o[3]), slice(o[5], o[6]), slice(o[3], o[4]),
                      slice(o[3], o[3] + 2 * pl.hc), slice(o[4], o[5]), slice(o[6], o[7]),
                      slice(o[7], o[8]) if compensate else slice(o[6], o[7]), slice(o[8], o[9]))
        self.pvel_shape = (hp, 2)
        self._fixed_rows = pl.rows_before_presolve(0)  # x-y rows besides the planes (before the presolve)
        self._ws = None  # (rows, the solvers' generations, altitude slot, workspace): _workspace's
        self.last_split = (0.0, 0.0, 0.0)  # seconds: planes, altitude MPC, x-y MPC (for the bench's probe)
        self.taken = False  # whether the last update took the compiled step

    def _workspace(self, a_step, p_step, n_plans: int, n_sensed: int, n_obstacles: int) -> tuple:
        """The altitude MPC's warm-start slot and the solver's workspace for the planes of
        ``n_plans`` plans, of up to ``n_sensed`` sensed vehicles and of ``n_obstacles`` obstacles
        (with their braking rows), as the MPCs' steps make them (altitude first, as the Python
        path asks); kept while the solver makes no other workspace and the rows fit."""
        hp = self.agent.hp
        total = self._fixed_rows + n_plans * self.rows_per_plan + n_sensed * hp + n_obstacles * (hp + 2)
        kept = self._ws
        made = (a_step.call.generation, p_step.call.generation)
        if kept is not None and total <= kept[0] and kept[1] == made:
            return kept[2], kept[3]
        alt_slot = a_step.workspace()[daqp_c.WS_SLOT:]
        ws = p_step.workspace(total)
        self._ws = (total, (a_step.call.generation, p_step.call.generation), alt_slot, ws)
        return alt_slot, ws

    @staticmethod
    def usable(agent) -> bool:
        """The agent's formulation allows the compiled step (each step also needs both MPCs on
        DAQP's C path: a solver can be swapped after construction, as the tests do)."""
        return agent.scenario.avoidance.formulation is Formulation.SAFE

    def update(self, obs, inbox, vel, ref_now, ref_p, ref_v):
        """The agent's command for this step, or None when it must take the Python path."""
        ag = self.agent
        alt, pl = ag.altitude, ag.planar
        a_step, p_step = alt._compiled, pl._compiled
        self.taken = False
        if a_step is None or p_step is None or ag.failed or not inbox or not ag.history or ag.plan is None:
            return None
        msgs, others, mine, me, made = stacked_plans(inbox, ag.history)
        if mine is None:
            return None
        sensed, obstacles = obs.neighbours, stacked_obstacles(obs.obstacles)
        alt_slot, ws = self._workspace(a_step, p_step, len(msgs), len(sensed), len(obstacles))
        out, buffer = np.empty(self.size + len(msgs)), plan_buffer(ag.hp + 1)
        (count, n_sensed, n_obstacle, first, last, solves, iters_a, c_alt, s_pl, iters_p, c_pl, thrust, slack, near,
         grown, t_planes, t_alt, t_pl) = cascade_step(
            (others, mine, me, obs.step, sensed.agents, sensed.positions, sensed.velocities, sensed.radius, obstacles),
            self.plane_consts, alt._consts, a_step.scratch, alt_slot, self.agent_consts, obs.state, vel, ag.thrust,
            ag.plan, ref_p, ref_v, ag.planar_u_prev, p_step._fixed, pl.slack_at, ws, out, buffer, self.clock)
        self.taken = True
        if grown:
            p_step._fit(grown)
        self.last_split = (t_planes, t_alt, t_pl)
        alt.solver.last_c_time = c_alt + c_pl  # one solver: both MPCs' DAQP time this step
        v = self.views
        alt_out = MPCOutcome(out[v[3]], out[v[0]], out[v[1]], out[v[2]], STATUS_BY_CODE[first],
                             alt.fallback(solves, STATUS_BY_CODE[last]), t_alt, iters_a)
        status = STATUS_BY_CODE[s_pl]
        pl._prev_x = out[v[4]]
        pl_out = MPCOutcome(out[v[7]], out[v[5]], buffer[3:], out[v[6]].reshape(self.pvel_shape), status,
                            Fallback.NONE if status is QPStatus.OPTIMAL else Fallback.HOLD, t_pl, iters_p, slack, near)
        plan_steps = covered_by(msgs, made, out[self.size:], count)
        return ag._commit(thrust, out[v[8]], out[v[9]], buffer, alt_out, pl_out, count * self.rows_per_plan + n_sensed,
                          n_obstacle, plan_steps, ref_now)
