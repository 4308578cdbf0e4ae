"""The agent's step (:meth:`~.agent.AgentController.update`) in one compiled call, for its usual
case: the safe formulation with planes only (every sensed neighbour covered by a separating
plane, no obstacle sensed), both MPCs on DAQP's C path.

:func:`cascade_step` runs the kernels :meth:`~.agent.AgentController.update` calls one after the
other — the separating planes (:func:`~swarmpc.coordination.compiled.separating_rows`), the
altitude step (:func:`~.compiled_mpc.altitude_step`), the x-y step
(:func:`~.compiled_mpc.planar_step`) — with the arithmetic between them (the thrust f_t(k),
the altitude plan fitted to the x-y horizon, the linearisation points, the x-y model's gain and
input bound) written as the Python path writes it, on the same data, so the result is the same
bit for bit (``tests/test_cascade.py``). The Python before and after (inputs, outcomes, the
command) is the agent's and the MPCs' own (:meth:`~.altitude.AltitudeMPC.outcome`,
:meth:`~.planar.PlanarMPC.outcome`, :meth:`~.agent.AgentController._command`). What goes is
the Python between the kernels, and numba's conversion of their arguments three times over.

Any other step (an obstacle or an unheard neighbour in range, another solver or formulation, a
failed agent) takes the Python path: the kernel looks at the sensed neighbours before solving
anything and returns at once when one is not covered.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types

from ..coordination.avoidance import (MAX_PLAN_AGE, PLANE_FIRST_STEP, covered_by, plane_rows, stacked_plans,
                                      tight_steps)
from ..coordination.compiled import plane_layout, separating_rows
from ..dynamics.state import S
from ..scenario.schema import Formulation
from . import altitude_rows, daqp_c, planar_rows
from .compiled_mpc import altitude_step, planar_step
from .qp_problem import QPStatus, _status_of

_clock_gettime = types.ExternalFunction("clock_gettime", types.int32(types.int32, types.voidptr))
_MONOTONIC = 1  # CLOCK_MONOTONIC (Linux), as time.perf_counter
_Z, _PHI, _THETA = int(S.Z), int(S.PHI), int(S.THETA)


@njit(cache=True)
def _now(buf):
    _clock_gettime(_MONOTONIC, buf.ctypes)
    return buf[0] + 1e-9 * buf[1]


@njit(cache=True)
def cascade_step(planes, plane_consts, alt_args, alt_consts, beta, alt_fixed, alt_slot, thrust_bounds, state, vel,
                 plan, ref_p, ref_v, u_prev, u_meas, xy_consts, pl_fixed, ws, clock):
    """The step of :meth:`~.agent.AgentController.update` for planes only (module docstring).

    ``planes``, ``plane_consts``: :func:`~swarmpc.coordination.compiled.separating_rows`' arguments
    (those that change, with the sensed neighbours' ids, and those that do not); ``alt_*``:
    :func:`~.compiled_mpc.altitude_step`'s, its DAQP workspace being ``ws`` (the x-y MPC's: one
    solver) with the altitude's warm-start slot ``alt_slot``;
    ``thrust_bounds`` (10f); ``state``, ``vel``: the measured state (12,) and v_I (3,); ``plan``:
    the own previous plan (Hp+1, 3); ``ref_p``/``ref_v``: the references at k+1.. (rows, 3);
    ``u_prev``/``u_meas``: the x-y MPC's u(k-1) and realised u; ``xy_consts``: Ts, m, and with
    ``compensate`` (thrust compensation) its gain is that of ``hover`` and its bound
    ``input_bound`` f_t(k) / hover;
    ``pl_fixed``: :func:`~.compiled_mpc.planar_step`'s constants and buffers.

    Returns (covered, the planes' used mask, count and rows, the altitude step's
    outputs and its moves, positions and velocities, f_t(k), the fitted altitude plan, the x-y gain
    and bound, the x-y step's outputs, x, positions and velocities, the rows its buffer was grown to or 0, and the
    seconds taken by the planes, the altitude MPC and the x-y MPC). When a sensed neighbour is
    not covered nothing is solved (covered False): only the planes are made."""
    t0 = _now(clock)
    others, mine, me, step, sensed = planes
    first, max_age, eps, a_max, dev_ts, cap = plane_consts
    ts, mass, compensate, hover, input_bound = xy_consts
    hp = plan.shape[0] - 1
    used, count, normal, offset = separating_rows(others, mine, me, step, hp, first, max_age, eps, a_max, dev_ts, cap)
    hs_step, hs_kind, hs_lead, hs_source, covered = plane_layout(others, used, first + 1, hp, sensed)
    hs = (hs_step, normal, offset, hs_kind, hs_lead, hs_source)  # the rows, in HalfSpaces' field order
    alt_c = altitude_rows.altitude_constants(*alt_consts)
    hp_z, hc_z = alt_c[altitude_rows.SP].shape
    moves, a_pos, a_vel, z_plan = np.empty(hc_z), np.empty(hp_z), np.empty(hp_z), np.empty(hp)
    x = np.empty(planar_rows.planar_constants(*pl_fixed[0])[planar_rows.LB].shape[0])
    pos, pvel = np.empty((hp, 3)), np.empty((hp, 2))
    if not covered:
        return (False, used, count, hs, 0, True, 0, True, 0, 0, 0.0, moves, a_pos, a_vel, 0.0, z_plan, 0.0, 0.0, 0, 0,
                0.0, True, x, pos, pvel, 0, 0.0, 0.0, 0.0)
    t1 = _now(clock)
    # the altitude MPC (its moves zero and its plan the held thrust's when it fails), and its thrust
    alt_ws = ws[:daqp_c.WS_SLOT] + alt_slot
    flag0, finite0, flag, finite, solves, iters_a, c_alt = altitude_step(alt_args, alt_consts, beta, *alt_fixed,
                                                                         alt_ws, moves, a_pos, a_vel)
    thrust = min(max(alt_args[2] + moves[0], thrust_bounds[0]), thrust_bounds[1])
    t2 = _now(clock)
    # the x-y MPC (AgentController.update, _fit_horizon, _linearization_points, PlanarMPC.update)
    n_alt = a_pos.shape[0]
    for i in range(hp):
        z_plan[i] = a_pos[i] if i < n_alt else a_pos[n_alt - 1]
    around = np.empty((hp, 3))
    around[:-1] = plan[2:]
    around[-1] = plan[-1]
    around[:, 2] = z_plan
    gain_thrust = hover if compensate else thrust
    gain = -ts * gain_thrust / mass
    bound = input_bound * thrust / hover if compensate else input_bound
    args = (state[0:2], vel[0:2], u_prev, u_meas, gain, bound, ref_p[:hp, :2], ref_v[:hp, :2], around, z_plan) + hs
    flag_p, iters_p, c_pl, finite_p, needed = planar_step(args, gain, z_plan, ws, x, pos, pvel, *pl_fixed)
    grown = 0
    if needed:  # as PlanarStep.solve: room for the rows kept (the caller keeps the larger buffers)
        consts, hess, lin, a, lower, upper, keys, eq, free_p, free_v = pl_fixed
        grown = max(2 * needed, 64)
        flag_p, iters_p, c_pl, finite_p, needed = planar_step(
            args, gain, z_plan, ws, x, pos, pvel, consts, hess, lin, np.empty((grown, a.shape[1])),
            np.empty(grown), np.empty(grown), np.empty(grown, np.int64), np.zeros(grown, np.bool_), free_p, free_v)
    t3 = _now(clock)
    return (True, used, count, hs, flag0, finite0, flag, finite, solves, iters_a, c_alt, moves, a_pos, a_vel, thrust,
            z_plan, gain, bound, flag_p, iters_p, c_pl, finite_p, x, pos, pvel, grown, t1 - t0, t2 - t1, t3 - t2)


class Cascade:
    """:func:`cascade_step` for one agent: whether and how its step can take it."""

    def __init__(self, agent) -> None:
        self.agent = agent
        self.clock = np.zeros(2, dtype=np.int64)
        alt, pl = agent.altitude, agent.planar
        self.thrust_bounds = np.array([alt._thrust_lower, alt.cfg.thrust_bound])
        self.rows_per_plan = agent.hp - PLANE_FIRST_STEP + 1
        dev, cfg = agent.deviation, agent.scenario.planar_mpc
        eps = tight_steps(agent.tightening, PLANE_FIRST_STEP, agent.hp)
        self.plane_consts = (PLANE_FIRST_STEP - 1, MAX_PLAN_AGE, eps, dev.a_max, dev.ts, dev.cap)  # constant per agent
        self.xy_consts = (agent.ts, agent.vehicle.mass, cfg.thrust_compensation, agent.vehicle.hover_thrust,
                          cfg.input_bound)
        self.last_split = (0.0, 0.0, 0.0)  # seconds: planes, altitude MPC, x-y MPC (for the bench's probe)
        self.taken = False  # whether the last update took the compiled step

    @staticmethod
    def usable(agent) -> bool:
        """The agent's formulation allows the compiled step (each step also needs both MPCs on
        DAQP's C path: a solver can be swapped after construction, as the tests do)."""
        return agent.scenario.avoidance.formulation is Formulation.SAFE

    def update(self, obs, inbox, vel, ref_now, ref_p, ref_v):
        """(the agent's command for this step, None) or, when it must take the Python path, (None,
        the separating planes and whom they cover, if they were made: see
        :meth:`~.agent.AgentController.constraints`)."""
        ag = self.agent
        alt, pl = ag.altitude, ag.planar
        a_step, p_step = alt._compiled, pl._compiled
        self.taken = False
        if (a_step is None or p_step is None or ag.failed or obs.obstacles or not inbox or not ag.history
                or ag.plan is None):
            return None, None
        msgs, others, mine, me, made = stacked_plans(inbox, ag.history)
        if mine is None:
            return None, None
        state = obs.state
        beta = alt.gain(state[_PHI], state[_THETA])
        thrust_prev = ag.thrust
        alt_args = alt.step_args(state[_Z], vel[2], thrust_prev, beta, ref_p[:ag.hp_z, 2], ref_v[:ag.hp_z, 2])
        u_prev, u_meas, _, _ = ag._planar_inputs(state, None)
        alt_ws = a_step.workspace()  # altitude first, as the Python path asks
        ws = p_step.workspace(2 * pl.hc + len(msgs) * self.rows_per_plan + pl._n_speed_rows())
        planes = (others, mine, me, obs.step, obs.neighbours.agents)
        (covered, used, count, rows, flag0, finite0, flag, finite, solves, iters_a, c_alt, moves, a_pos, a_vel,
         thrust, z_plan, gain, bound, flag_p, iters_p, c_pl, finite_p, x, pos, pvel, grown, t_planes, t_alt,
         t_pl) = cascade_step(
            planes, self.plane_consts, alt_args, alt._consts, beta, a_step.fixed, alt_ws[daqp_c.WS_SLOT:],
            self.thrust_bounds, state, vel, ag.plan, ref_p, ref_v, u_prev, u_meas, self.xy_consts, p_step._fixed, ws,
            self.clock)
        if not covered:  # the planes are made: the Python path takes them
            return None, plane_rows(rows, covered_by(msgs, made, used, count))
        self.taken = True
        if grown:
            p_step._fit(grown)
        self.last_split = (t_planes, t_alt, t_pl)
        alt.solver.last_c_time = c_alt + c_pl  # one solver: both MPCs' DAQP time this step
        alt_out = alt.outcome(*a_step.result(moves, flag0, finite0, flag, finite, solves, iters_a, a_pos, a_vel),
                              beta, thrust_prev, t_alt)
        status = _status_of(flag_p, finite_p)
        optimal = status is QPStatus.OPTIMAL
        pl_out = pl.outcome(x if optimal else None, status, iters_p, (pos, pvel) if optimal else None,
                            p_step.free_p, p_step.free_v, z_plan, gain, u_prev, bound, t_pl)
        plan_steps = covered_by(msgs, made, used, count)
        return ag._command(state, thrust, alt_out, pl_out, count * self.rows_per_plan, 0, plan_steps, ref_now), None
