"""The agent's step (:meth:`~.agent.AgentController.update`) in one compiled call, for its usual
case: the safe formulation with no obstacle sensed, both MPCs on DAQP's C path.

:func:`cascade_step` runs what :meth:`~.agent.AgentController.update` runs, in the same order
on the same data, through the same compiled code: the separating planes
(:func:`~swarmpc.kernels.planes.separating_rows`), the altitude step's arguments and the
step (:func:`~.compiled_mpc.altitude_step`), the thrust, the x-y inputs, the altitude plan
fitted to the x-y horizon and the linearisation points, the tangent planes of the neighbours
sensed but not covered by a separating plane (:func:`~swarmpc.kernels.planes.sensed_rows`,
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

from ..coordination.avoidance import (CENTRED, MAX_PLAN_AGE, PLANE_FIRST_STEP, _sensed_layout, covered_by,
                                      plane_rows_used, stacked_plans, tight_steps)
from ..coordination.messages import plan_buffer
from ..kernels import daqp_c
from ..kernels.cascade import cascade_step, out_layout
from ..kernels.safe_rows import stacked_obstacles
from ..scenario.schema import Formulation
from .altitude import Fallback, MPCOutcome
from .qp_problem import STATUS_BY_CODE, QPStatus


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
                             braking.decel, braking.jerk, braking.lag, CENTRED, agent.crossing)  # constant per agent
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
        return ag._commit(thrust, out[v[8]], out[v[9]], buffer, alt_out, pl_out,
                          plane_rows_used(others, out[self.size:], ag.hp) + n_sensed,
                          n_obstacle, plan_steps, ref_now)
