"""The agent's step (:meth:`~.agent.AgentController.update`) with DAQP: one compiled call,
:func:`~swarmpc.kernels.cascade.cascade_step`, for every case: either formulation, obstacles in
range or not, plans received or lost, a failed agent (no rows), thrust compensation.

The call makes the step's avoidance rows (the safe formulation's separating planes from the plan
pairs held, :func:`~swarmpc.kernels.planes.separating_rows`, then the obstacles', the unheard
vehicles' and the braking rows, :func:`~swarmpc.kernels.safe_rows.safe_rows`; or the paper
formulation's keep-out spheres, made here by :meth:`~.agent.AgentController.paper_keepouts`,
linearised around the previous plan and re-linearised around each pass's plan), the altitude
step, the thrust, the x-y inputs, the x-y step, the input applied, the set-point and the new plan,
written where its message is made; the plan window's choice of plan pairs is made in the call
too (:func:`~swarmpc.kernels.window.window_pairs`). What is left in Python is stacking the
inbox's plans and making the outcome and command objects, from views of one output buffer: a numba call pays
~0.35 µs for each array it returns, ~0.1 µs for each it is passed (``benchmarks/call_cost.py``).

A solver other than DAQP's C path (SLSQP, the paper's SQP; an object that records its problems)
takes the reference step instead (:mod:`.reference_step`); ``tests/test_agent_step.py`` checks
the two against each other.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..coordination.avoidance import CENTRED, PLANE_FIRST_STEP, _sensed_layout, tight_steps
from ..coordination.messages import plan_buffer
from ..coordination.window import MAX_PLAN_AGE, covered
from ..kernels import daqp_c
from ..kernels.cascade import AgentConstants, PlaneConstants, cascade_step, out_layout
from ..kernels.planes import WINDOW_LAST_STEP
from ..coordination.sensing import NO_AGENTS
from ..kernels.safe_rows import NO_OBSTACLES, stacked_obstacles
from ..scenario.schema import Formulation
from .altitude import Fallback, MPCOutcome
from .qp_problem import STATUS_BY_CODE, QPStatus


#: no plans (stacked as ``PlanMessage.packed``), read-only as a message's; nothing acknowledged
NO_PLANS = np.zeros((0, 3))
NO_PLANS.setflags(write=False)
NO_ACKS = np.zeros(0, dtype=np.int64)
#: no keep-out spheres: steps, centres, distances, kinds (:class:`~..coordination.constraints.KeepOuts`)
NO_KEEPOUTS = (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64))


class OutViews(NamedTuple):
    """The parts of :func:`cascade_step`'s ``out`` buffer the step's outcome is made of (slices):
    the altitude MPC's moves (Hc_z,), positions and velocities (Hp_z,), f_t(k) (1,); the x-y
    decision x (n,), its moves (2 Hc,), the x-y velocities (Hp, 2) flattened, u(k) (2,), the input
    applied (2,: u(k) itself without thrust compensation) and the attitude set-point (3,)."""

    alt_moves: slice
    alt_positions: slice
    alt_velocities: slice
    thrust: slice
    x: slice
    xy_moves: slice
    xy_velocities: slice
    u: slice
    applied: slice
    setpoint: slice


class Cascade:
    """:func:`cascade_step` for one agent: whether and how its step can take it."""

    def __init__(self, agent) -> None:
        self.agent = agent
        self.clock = np.zeros(2, dtype=np.int64)
        alt, pl = agent.altitude, agent.planar
        dev, cfg, vehicle, tight, hp, braking = (agent.deviation, agent.scenario.planar_mpc, agent.vehicle,
                                                 agent.tightening, agent.hp, agent.braking)
        # plane rows per sender, at most: its newest pair's over the horizon, its older pairs' near rows
        self.rows_per_sender = hp - PLANE_FIRST_STEP + 1 + MAX_PLAN_AGE * (WINDOW_LAST_STEP - PLANE_FIRST_STEP + 1)
        sensed = _sensed_layout(hp, agent.ts, tight, dev)  # sensed_planes'
        # one array (numba converts each array argument on every call): eps(h) of the planes, the sensed
        # vehicles' tables, eps(h) of the obstacles
        tables = np.concatenate((tight_steps(tight, PLANE_FIRST_STEP, hp), *sensed, tight_steps(tight, 1, hp)))
        self.plane_consts = PlaneConstants(
            first=PLANE_FIRST_STEP - 1, max_age=MAX_PLAN_AGE, tables=tables, dev_ts=dev.ts,
            radius=vehicle.radius, eps_end=float(tight_steps(tight, hp, hp)[0]),
            braking=agent.scenario.avoidance.braking_rows, decel=braking.decel, jerk=braking.jerk, lag=braking.lag,
            centred=CENTRED, crossing=agent.crossing)
        compensate = cfg.thrust_compensation
        self.agent_consts = AgentConstants(
            beta_scale=alt._beta_scale, thrust_lower=float(alt._thrust_lower), thrust_upper=float(alt._thrust_bound),
            ts=agent.ts, mass=vehicle.mass, compensate=compensate, hover=vehicle.hover_thrust,
            input_bound=float(cfg.input_bound))
        self._plane_tuple, self._agent_tuple = tuple(self.plane_consts), tuple(self.agent_consts)  # (cascade_step's)
        o = out_layout(alt.hc, agent.hp_z, pl.n, hp)
        self.size = o.size
        self.views = OutViews(
            alt_moves=slice(o.moves, o.apos), alt_positions=slice(o.apos, o.avel), alt_velocities=slice(o.avel, o.x),
            thrust=slice(o.thrust, o.u), x=slice(o.x, o.pvel), xy_moves=slice(o.x, o.x + 2 * pl.hc),
            xy_velocities=slice(o.pvel, o.thrust), u=slice(o.u, o.applied),
            applied=slice(o.applied, o.setpoint) if compensate else slice(o.u, o.applied),
            setpoint=slice(o.setpoint, o.size))
        self.pvel_shape = (hp, 2)
        self._fixed_rows = pl.rows_before_presolve(0)  # x-y rows besides the planes (before the presolve)
        self._ws = None  # (rows, the solvers' generations, altitude slot, workspace): _workspace's
        self.last_split = (0.0, 0.0, 0.0)  # seconds: planes, altitude MPC, x-y MPC (for the bench's probe)

    def _workspace(self, a_step, p_step, n_senders: int, n_sensed: int, n_obstacles: int, n_keep: int) -> tuple:
        """The altitude MPC's warm-start slot and the solver's workspace for the planes of the
        plan pairs of ``n_senders`` senders, of up to ``n_sensed`` sensed vehicles and of ``n_obstacles`` obstacles
        (with their braking rows) and ``n_keep`` keep-outs, as the MPCs' steps make them (altitude first, as the Python
        path asks); kept while the solver makes no other workspace and the rows fit."""
        hp = self.agent.hp
        total = self._fixed_rows + n_senders * self.rows_per_sender + n_sensed * hp + n_obstacles * (hp + 2) + n_keep
        kept = self._ws
        made = (a_step.call.generation, p_step.call.generation)
        if kept is not None and total <= kept[0] and kept[1] == made:
            return kept[2], kept[3]
        alt_slot = a_step.workspace()[daqp_c.WS_SLOT:]
        ws = p_step.workspace(total)
        self._ws = (total, (a_step.call.generation, p_step.call.generation), alt_slot, ws)
        return alt_slot, ws

    def usable(self) -> bool:
        """Whether both MPCs solve through DAQP's C entry point, the only solver the compiled step
        calls (another solver object, SLSQP or one that records its problems, takes the
        reference step, :mod:`.reference_step`)."""
        ag = self.agent
        return ag.altitude._compiled is not None and ag.planar._compiled is not None

    def update(self, obs, inbox, vel, ref_now, ref_p, ref_v):
        """The agent's command for this step."""
        ag = self.agent
        alt, pl = ag.altitude, ag.planar
        a_step, p_step = alt._compiled, pl._compiled
        inbox_plans, acks, n_inbox, window = NO_PLANS, NO_ACKS, 0, ag.history.window
        sensed, obstacles, keeps, passes = NO_AGENTS, NO_OBSTACLES, NO_KEEPOUTS, 1
        n_keep_agent = n_keep_obstacle = 0
        if ag.failed:  # silent and holding its position: no rows
            pass
        elif ag.scenario.avoidance.formulation is Formulation.PAPER:  # keep-outs, linearised in the call
            keep, n_keep_agent, n_keep_obstacle = ag.paper_keepouts(obs, inbox)
            keeps = tuple(_writable(a) for a in (keep.step, keep.center, keep.distance, keep.kind))
            passes = 1 + ag.scenario.avoidance.relinearizations
        else:  # separating planes from the plan pairs held, the sensed vehicles and obstacles
            sensed, obstacles = obs.neighbours, stacked_obstacles(obs.obstacles)
            if inbox and ag.history:
                inbox_plans, acks = window.inbox_arrays(inbox)
                n_inbox = len(inbox)
        alt_slot, ws = self._workspace(a_step, p_step, n_inbox, len(sensed), len(obstacles),
                                       keeps[0].shape[0])
        out, buffer, pairs = np.empty(self.size), plan_buffer(ag.hp + 1), np.empty(3 * n_inbox, dtype=np.int64)
        while True:
            (count, n_planes, n_sensed, n_obstacle, first, last, solves, iters_a, c_alt, s_pl, iters_p, c_pl, thrust,
             slack, near, grown, older, t_planes, t_alt, t_pl) = cascade_step(
                (inbox_plans, acks, window.held, window.keep, ag.id, obs.step, sensed.agents,
                 sensed.positions, sensed.velocities, sensed.radius, obstacles, keeps, passes),
                self._plane_tuple, alt._consts, a_step.scratch, alt_slot, self._agent_tuple, obs.state, vel, ag.thrust,
                ag.plan, ref_p, ref_v, ag.planar_u_prev, p_step._fixed, pl.slack_at, ws, out, buffer, pairs, self.clock)
            if count >= 0:
                break
            window.grow(inbox)  # more senders than the window has rows for: nothing was done
        if grown:
            p_step._fit(grown)
        self.last_split = (t_planes, t_alt, t_pl)
        alt.solver.last_c_time = c_alt + c_pl  # one solver: both MPCs' DAQP time this step
        v = self.views
        alt_out = MPCOutcome(out[v.thrust], out[v.alt_moves], out[v.alt_positions], out[v.alt_velocities],
                             STATUS_BY_CODE[first], alt.fallback(solves, STATUS_BY_CODE[last]), t_alt, iters_a)
        status = STATUS_BY_CODE[s_pl]
        pl._prev_x = out[v.x]
        pl_out = MPCOutcome(out[v.u], out[v.xy_moves], buffer[3:], out[v.xy_velocities].reshape(self.pvel_shape),
                            status, Fallback.NONE if status is QPStatus.OPTIMAL else Fallback.HOLD, t_pl, iters_p,
                            slack, near)
        plan_steps = covered(pairs, older) if n_inbox else {}
        n_agent = n_planes + n_sensed + n_keep_agent
        return ag._commit(thrust, out[v.applied], out[v.setpoint], buffer, alt_out, pl_out, n_agent,
                          n_obstacle + n_keep_obstacle, plan_steps, ref_now)


def _writable(rows: np.ndarray) -> np.ndarray:
    """A keep-out field as the compiled step takes it: writable (a copy of a read-only one)."""
    return rows if rows.flags.writeable else rows.copy()
