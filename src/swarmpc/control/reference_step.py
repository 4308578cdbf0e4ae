"""The reference step: the agent's step through solver objects, for any solver.

With DAQP the agent's step is one compiled call (:mod:`.cascade`). Any other solver object takes
this step: SLSQP (``[simulation] solver = "slsqp"``, the closest to the paper's SQP: with the
paper formulation it solves the nonconvex problem with true distances), or a solver that records
or checks the problems it is given (the tests hand the MPCs a wrapper of DAQP's Python entry
point, or quadprog). The MPCs build their problems with the same kernels as the compiled step
(:func:`~swarmpc.kernels.altitude_rows.altitude_qp`, :func:`~swarmpc.kernels.planar_rows.planar_qp`)
and the rows are the formulation's (:meth:`~.agent.AgentController.constraints`); what differs is
that each problem goes through ``solver.solve``. ``tests/test_agent_step.py`` checks that with
DAQP behind a solver object this step and the compiled one fly the same closed loop.
"""

from __future__ import annotations

import numpy as np

from ..coordination.constraints import HalfSpaces, KeepOuts
from ..coordination.messages import plan_buffer
from ..dynamics.state import POS, S
from ..kernels.setpoints import attitude_setpoint, from_hover_units, virtual_from_attitude

_Z, _PHI, _THETA, _PSI = int(S.Z), int(S.PHI), int(S.THETA), int(S.PSI)


class ReferenceStep:
    """:meth:`update`: one MPC step of ``agent`` (an :class:`~.agent.AgentController`), altitude
    first, then x-y with this step's thrust (Sec. III-D), each MPC through its solver object."""

    def __init__(self, agent) -> None:
        self.agent = agent

    def update(self, obs, inbox, vel, ref_now, ref_p, ref_v):
        """The agent's command for this step (the same arguments as ``Cascade.update``)."""
        ag = self.agent
        state = obs.state
        hz, hp = ag.hp_z, ag.hp
        alt = ag.altitude.update(state[_Z], vel[2], state[_PHI], state[_THETA], ag.thrust, ref_p[:hz, 2],
                                 ref_v[:hz, 2])
        thrust = float(alt.u[0])
        z_plan = _fit_horizon(alt.positions, hp)
        around = self._linearization_points()
        around[:, 2] = z_plan
        if ag.failed:
            keep, half, plan_steps, n_agent, n_obstacle = KeepOuts.empty(), HalfSpaces.empty(), {}, 0, 0
        else:
            keep, half, plan_steps, n_agent, n_obstacle = ag.constraints(obs, inbox, around)
        u_prev, u_meas, gain_thrust, input_bound = self._planar_inputs(state, thrust)
        pl = ag.planar.update(state[POS][:2], vel[:2], gain_thrust, u_prev, ref_p[:hp, :2], ref_v[:hp, :2], z_plan,
                              keep, half, around, u_meas, input_bound=input_bound)
        return self._command(state, thrust, alt, pl, n_agent, n_obstacle, plan_steps, ref_now)

    def _linearization_points(self) -> np.ndarray:
        """The own previous plan shifted to steps k+1..k+Hp (last point held)."""
        hp, plan = self.agent.hp, self.agent.plan
        out = np.empty((hp, 3))  # rows 2..Hp of the plan (Hp + 1 rows: handshake and update), then Hp again
        out[:-1], out[-1] = plan[2:], plan[-1]
        return out

    def _planar_inputs(self, state: np.ndarray, thrust: float) -> tuple:
        """The x-y MPC's u(k-1), realised u (11a-b), the thrust of its gain and its input bound.

        With thrust compensation it decides in hover-thrust units (u_n = u f_t / (m g)), so the
        x-y model's gain -Ts f_t/m is the constant -Ts g and plans stay valid when the thrust
        changes; :meth:`_command` applies u = u_n m g / f_t(k), within |u| <= input_bound. The
        bound in those units is input_bound f_t(k) / (m g)."""
        ag = self.agent
        realised = np.array(virtual_from_attitude(state[_PHI], state[_THETA], state[_PSI]))
        if not ag.scenario.planar_mpc.thrust_compensation:
            return ag.planar_u_prev, realised, thrust, None
        hover = ag.vehicle.hover_thrust
        return (ag.planar_u_prev, realised * (ag.thrust / hover), hover,
                ag.scenario.planar_mpc.input_bound * thrust / hover)

    def _command(self, state, thrust, alt, pl, n_agent, n_obstacle, plan_steps, ref_now):
        """The step's command from the two MPCs' outcomes (``agent._commit`` keeps what the agent
        holds until the next step)."""
        ag = self.agent
        u_x, u_y = pl.u.tolist()
        if ag.scenario.planar_mpc.thrust_compensation:  # back from hover-thrust units (_planar_inputs)
            u_x, u_y = from_hover_units(u_x, u_y, ag.vehicle.hover_thrust, thrust, ag.scenario.planar_mpc.input_bound)
            applied = np.array([u_x, u_y])
        else:
            applied = pl.u
        setpoint = np.array([*attitude_setpoint(u_x, u_y, state[_PSI]), 0.0])  # psi_d = 0 (paper, Sec. IV-A)
        buffer = plan_buffer(pl.positions.shape[0] + 1)  # the message is made in it
        buffer[2], buffer[3:] = state[POS], pl.positions
        return ag._commit(thrust, applied, setpoint, buffer, alt, pl, n_agent, n_obstacle, plan_steps, ref_now)


def _fit_horizon(values: np.ndarray, horizon: int) -> np.ndarray:
    """Truncate, or extend by holding the last value, to ``horizon`` entries."""
    if values.size >= horizon:
        return values[:horizon].copy()
    return np.concatenate((values, np.full(horizon - values.size, values[-1])))
