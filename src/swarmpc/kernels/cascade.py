"""The agent's step in the safe formulation in one compiled call (:func:`cascade_step`); its
Python side is :class:`~swarmpc.control.cascade.Cascade`."""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import types

from . import jit

from ..dynamics.state import POS, S
from . import altitude_rows, daqp_c, planar_rows
from .mpc_step import _optimal, altitude_step, planar_step, row_buffers
from .planar_rows import planar_plan_into
from .planes import plane_layout, separating_rows
from .spheres import tangent_rows
from .window import pairs_used, window_pairs
from .qp_status import status_code
from .safe_rows import _append, safe_rows
from .setpoints import attitude_setpoint, from_hover_units, virtual_from_attitude

_Z, _PHI, _THETA, _PSI = int(S.Z), int(S.PHI), int(S.THETA), int(S.PSI)
_P0, _P1 = POS.start, POS.stop  # x, y, z
_clock_gettime = types.ExternalFunction("clock_gettime", types.int32(types.int32, types.voidptr))


_MONOTONIC = 1  # CLOCK_MONOTONIC (Linux), as time.perf_counter

#: What :func:`cascade_step` needs of the avoidance rows that does not change (one per agent):
#: first: the first prediction step with a separating plane, minus one; max_age: the oldest plan
#: used, steps; tables: eps(h) of the planes (h = first+1..Hp), then h Ts, eps(h) and the drift
#: bound of the sensed vehicles and eps(h) of the obstacles (h = 1..Hp), m and s, in one array;
#: dev_ts: Ts of the plans' steps, s; radius: r_ag, m;
#: eps_end: eps(Hp), m; braking: whether obstacles get braking rows; decel (m/s^2), jerk (m/s^3),
#: lag (s): the braking model; centred: m, the centring tolerance of the braking rows;
#: crossing: the crossing-traffic rule (cos, sin, decel, jerk, lag), ``planes.NO_CROSSING`` off.
PlaneConstants = namedtuple("PlaneConstants", "first max_age tables dev_ts radius eps_end braking decel "
                                              "jerk lag centred crossing")

#: What :func:`cascade_step` needs of the agent that does not change: beta_scale = -Ts/m (s/kg);
#: thrust_lower, thrust_upper: the thrust bounds (10f), N; ts: Ts, s; mass: m, kg; compensate:
#: whether thrust compensation is on; hover: m g, N; input_bound: |u| bound of (18f).
AgentConstants = namedtuple("AgentConstants", "beta_scale thrust_lower thrust_upper ts mass compensate hover "
                                              "input_bound")

#: Where :func:`cascade_step` writes into its ``out`` buffer (offsets; :func:`out_layout`).
OutLayout = namedtuple("OutLayout", "moves apos avel x pvel thrust u applied setpoint size")


@jit
def _now(buf):
    _clock_gettime(_MONOTONIC, buf.ctypes)
    return buf[0] + 1e-9 * buf[1]


@jit
def out_layout(hc_z, hp_z, n, hp):
    """Where :func:`cascade_step` writes into its ``out`` buffer: the offsets of the altitude moves
    (Hc_z,), its positions and velocities (Hp_z,), the x-y decision x (n,), the x-y velocities
    (Hp, 2), f_t(k) (1,), the x-y input u(k) (2,), the input applied (2,) and the attitude
    set-point (3,), and (``size``) the size of the buffer (an :data:`OutLayout`)."""
    o_apos = hc_z
    o_avel = o_apos + hp_z
    o_x = o_avel + hp_z
    o_pvel = o_x + n
    o_thrust = o_pvel + 2 * hp
    o_u = o_thrust + 1
    o_applied = o_u + 2
    o_set = o_applied + 2
    return OutLayout(0, o_apos, o_avel, o_x, o_pvel, o_thrust, o_u, o_applied, o_set, o_set + 3)


@jit
def safe_row_constants(pc, ts, hp):
    """:func:`~.safe_rows.safe_rows`' ``consts`` from a :data:`PlaneConstants` (its ``tables``:
    eps(h) of the planes at h = first+1..Hp, then h Ts, eps(h) and the drift bound of the sensed
    vehicles and eps(h) of the obstacles at h = 1..Hp), Ts and Hp."""
    tables, e = pc.tables, hp - pc.first
    s_times, s_eps = tables[e:e + hp], tables[e + hp:e + 2 * hp]
    s_drift, o_eps = tables[e + 2 * hp:e + 3 * hp], tables[e + 3 * hp:]
    return (pc.radius, ts, s_times, s_eps, s_drift, o_eps, pc.eps_end, pc.braking, pc.decel, pc.jerk, pc.lag,
            pc.centred)


@jit
def _with_keepouts(rows, keeps, around):
    """``rows`` followed by the keep-out spheres ``keeps`` (steps, centres, distances, kinds)
    linearised around ``around`` (Hp, 3) (``constraints.linearize``: no look-ahead, no source)."""
    k_step, k_center, k_distance, k_kind = keeps
    points = np.empty((k_step.shape[0], 3))
    for i in range(k_step.shape[0]):
        points[i] = around[k_step[i] - 1]
    normal, offset = tangent_rows(points, k_center, k_distance)
    return _append(rows, k_step, normal, offset, k_kind, np.zeros(k_step.shape[0]),
                   np.full(k_step.shape[0], -1, np.int64))


@jit
def _planar_pass(args, gain, z_plan, ws, x, pos, pvel, pl_fixed, grown):
    """One x-y solve (:func:`~.mpc_step.planar_step`), made again in larger row buffers when the
    rows kept do not fit (as ``PlanarStep.solve``; the caller keeps the larger buffers: ``grown``
    rows, or 0). Returns the solve's exit flag, iterations, DAQP time, whether x is finite, and
    ``grown``."""
    n = x.shape[0]
    fixed = pl_fixed if grown == 0 else (pl_fixed[0], pl_fixed[1]) + row_buffers(grown, n)
    flag, iters, c_time, finite, needed = planar_step(args, gain, z_plan, ws, x, pos, pvel, *fixed)
    if needed:
        grown = max(2 * needed, 64)
        flag, iters, c_time, finite, needed = planar_step(args, gain, z_plan, ws, x, pos, pvel, pl_fixed[0],
                                                          pl_fixed[1], *row_buffers(grown, n))
    return flag, iters, c_time, finite, grown


@jit
def cascade_step(planes, plane_consts, alt_consts, alt_scratch, alt_slot, agent_consts, state, vel, thrust_prev, plan,
                 ref_p, ref_v, u_prev, pl_fixed, slack_at, ws, out, buffer, pairs, clock):
    """The step of :meth:`~.agent.AgentController.update` in the safe formulation (module docstring).

    ``planes``: what the rows are made from this step: the inbox's plans (stacked as
    ``PlanMessage.packed``), what each acknowledges, the plan window's arrays and whether the
    window keeps older plans (:func:`~.window.window_pairs`, which holds
    the inbox's plans and chooses the pairs), the own id, the step, the
    sensed vehicles (ids, positions, velocities, radius), the sensed obstacles
    (:func:`~swarmpc.kernels.safe_rows.stacked_obstacles`), and keep-out spheres to be linearised
    around the own previous plan (the paper formulation's eqs. 20-21: steps, centres, distances,
    kinds; :func:`~swarmpc.kernels.spheres.tangent_rows`) with the number of passes (1 + the
    re-linearisations around each pass's plan); ``plane_consts``: what does not
    change, a :data:`PlaneConstants` as a plain tuple (numba checks a named tuple's type on each
    call ~0.5 µs slower; likewise ``agent_consts``) (the planes' and :func:`~swarmpc.kernels.safe_rows.safe_rows`' constants, the
    tables in one array); ``alt_consts``,
    ``alt_scratch``: :func:`~.compiled_mpc.altitude_step`'s constants and buffer, its DAQP
    workspace being ``ws`` (the x-y MPC's: one solver) with the altitude's warm-start slot
    ``alt_slot``; ``agent_consts``: -Ts/m, the thrust bounds (10f), Ts, m, whether thrust
    compensation is on, the hover thrust and the input bound; ``state``, ``vel``: the measured
    state (12,) and v_I (3,); ``thrust_prev``: f_t(k-1); ``plan``: the own previous plan (Hp+1, 3);
    ``ref_p``/``ref_v``: the references at k+1.. (rows, 3); ``u_prev``: the x-y MPC's u(k-1);
    ``pl_fixed``: :func:`~.compiled_mpc.planar_step`'s constants and buffers; ``slack_at``:
    :func:`~.planar_rows.planar_input`'s.

    Writes the step's vectors into ``out`` (:func:`out_layout`), which plan pairs the planes used
    into ``pairs`` (three per inbox plan: :func:`~.window.pairs_used`) and the agent's new plan into ``buffer`` (Hp+3, 3) at rows 2..
    (:func:`~swarmpc.coordination.messages.plan_buffer`). Returns (the number of plans used, of
    separating-plane rows they gave, of sensed vehicles not covered by them (their tangent planes
    added), the altitude step's status
    codes (:func:`~.qp_problem.status_code`: first, last solve), solves, iterations and DAQP
    time, the x-y step's status code, iterations and DAQP time, f_t(k), the slack and near slack
    used, the rows the x-y buffer was grown to or 0, whether older plan pairs than the inbox's
    were stacked, and the seconds taken by the planes, the altitude MPC and the x-y MPC; the
    number of plans used is -1, and nothing else is done, when the plan window needs more rows)."""
    t0 = _now(clock)
    inbox, inbox_acks, held, keep, me, step, sensed, sensed_p, sensed_v, sensed_r, obstacles, keeps, \
        passes = planes
    pc, ac = PlaneConstants(*plane_consts), AgentConstants(*agent_consts)  # (passed as plain tuples)
    ok, others, mine = window_pairs(inbox, inbox_acks, held, pc.max_age, keep)
    if not ok:  # the window needs more rows: nothing done
        return (-1, 0, 0, 0, 0, 0, 0, 0, 0.0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0, False, 0.0, 0.0, 0.0)
    first, tables, crossing = pc.first, pc.tables, pc.crossing
    ts, mass, compensate, hover, input_bound = ac.ts, ac.mass, ac.compensate, ac.hover, ac.input_bound
    thrust_lower, thrust_upper = ac.thrust_lower, ac.thrust_upper
    hp = plan.shape[0] - 1
    eps = tables[:hp - first]
    row_consts = safe_row_constants(pc, ts, hp)
    used, count, normal, offset, hs_lead = separating_rows(others, mine, me, step, hp, first, pc.max_age, eps,
                                                           pc.dev_ts, crossing)
    hs_step, hs_kind, hs_source, unplanned = plane_layout(others, used, first + 1, hp, sensed)
    t1 = _now(clock)
    # the altitude MPC (AltitudeMPC.gain, step_args and update), its moves zero and its plan the
    # held thrust's when it fails, and its thrust (AltitudeMPC.outcome)
    alt_c = altitude_rows.altitude_constants(*alt_consts)
    hp_z, hc_z = alt_c.sp.shape
    pl_c = planar_rows.planar_constants(*pl_fixed[0])
    sp_xy, sv_xy = pl_c.sp, pl_c.sv
    hc, n = sp_xy.shape[1], pl_c.lb.shape[0]
    o = out_layout(hc_z, hp_z, n, hp)
    o_moves, o_apos, o_avel, o_x, o_pvel, o_thrust = o.moves, o.apos, o.avel, o.x, o.pvel, o.thrust
    o_u, o_applied, o_set = o.u, o.applied, o.setpoint
    moves, a_pos, a_vel = out[o_moves:o_apos], out[o_apos:o_avel], out[o_avel:o_x]
    phi, theta, psi = state[_PHI], state[_THETA], state[_PSI]
    beta = altitude_rows.adaptive_gain(ac.beta_scale, phi, theta)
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
    scale = thrust_prev / hover if compensate else 1.0  # (x 1.0 is exact: the reference step's bits)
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
    x, pos, pvel = out[o_x:o_pvel], buffer[3:], out[o_pvel:o_thrust].reshape((hp, 2))
    k_step = keeps[0]
    base = hs
    if k_step.shape[0]:
        hs = _with_keepouts(base, keeps, around)
    args = (state[_P0:_P0 + 2], vel[0:2], u_prev, u_meas, gain, bound, ref_p[:hp, :2], ref_v[:hp, :2], around,
            z_plan) + hs
    flag_p, iters_p, c_pl, finite_p, grown = _planar_pass(args, gain, z_plan, ws, x, pos, pvel, pl_fixed, 0)
    if k_step.shape[0] and passes > 1 and _optimal(flag_p, finite_p):
        # re-linearise the keep-outs around each pass's plan (as PlanarMPC.update); a pass that is not
        # optimal ends them, the last optimal one stands
        x_t, pos_t, pvel_t = np.empty(x.shape[0]), np.empty((hp, 3)), np.empty((hp, 2))
        for _ in range(passes - 1):
            hs = _with_keepouts(base, keeps, pos.copy())
            args = args[:10] + hs
            f, its, c, fin, grown = _planar_pass(args, gain, z_plan, ws, x_t, pos_t, pvel_t, pl_fixed, grown)
            iters_p, c_pl = iters_p + its, c_pl + c
            if not _optimal(f, fin):
                break
            x[:], pos[:], pvel[:] = x_t, pos_t, pvel_t
    elif not _optimal(flag_p, finite_p):  # as PlanarMPC.outcome: the inputs held, the plan of no moves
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
    older = pairs_used(others, used, pairs)
    return (count, normal.shape[0], n_sensed_rows, n_obstacle_rows, status_code(flag0, finite0), status_code(flag, finite), solves,
            iters_a, c_alt, status_code(flag_p, finite_p), iters_p, c_pl, thrust, slack, near, grown, older,
            t1 - t0 + t_sensed, t2 - t1, t3 - t2 - t_sensed)

