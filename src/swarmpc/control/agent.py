"""One agent's cascade (paper, Fig. 1): altitude LAMPC -> x-y LAMPC -> set-points -> attitude PID.

An agent knows its own state, the obstacles its sensor reports and the plans it received;
nothing else. ``update`` runs once per MPC step, ``attitude_torque`` once per inner-loop step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..coordination.avoidance import (
    MAX_PLAN_AGE,
    Braking,
    DeviationBound,
    Tightening,
    braking_planes,
    NO_CROSSING,
    crossing_rule,
    neighbour_keepouts,
    obstacle_keepouts,
    obstacle_planes,
    sensed_agent_keepouts,
    sensed_planes,
    separating_planes,
)
from ..coordination.constraints import HalfSpaces, KeepOuts
from ..coordination.messages import PlanHistory, PlanMessage, plan_buffer
from ..coordination.sensing import NO_AGENTS, SensedAgents, SensedObstacle
from ..dynamics.rigid_body import euler_rates, inertial_velocities
from ..dynamics.state import ANG, POS, S
from ..dynamics.vehicle import Vehicle
from ..observation import Observation
from ..reference import Reference
from ..scenario.schema import Formulation, HoverReference, Scenario
from .altitude import AltitudeMPC, MPCOutcome
from .attitude import AttitudePID
from .cascade import Cascade
from .planar import PlanarMPC
from .qp import make_solver
from ..kernels.setpoints import attitude_setpoint, from_hover_units, virtual_from_attitude


@dataclass(frozen=True)
class AgentCommand:
    """What one MPC step of one agent commands (eqs. 10-13), at two levels.

    - For a simulator with its own attitude controller: ``thrust`` f_t(k), N (collective, along
      the body's -z axis in NED), and ``setpoint`` (3,) [phi_d, theta_d, psi_d], rad (ZYX Euler,
      NED/FRD); :meth:`to_zup` gives them in z-up/FLU conventions.
    - For a simulator that takes body torques: the same thrust, and the torques of the attitude
      PID (eq. 19) from :meth:`swarmpc.Controller.torque` at the inner-loop rate.

    virtual: (2,) [u_x, u_y](k), the x-y MPC's virtual inputs (11a-b). plan: (Hp+1, 3) the
    positions it plans, m (row 0 measured, rows 1.. predicted; the altitude plan for z).
    altitude, planar: the two MPCs' outcomes (status, fallback, solve time, slack). n_agent_rows,
    n_obstacle_rows: avoidance rows of each kind in the x-y QP. plan_steps: per neighbour, the
    step s of the plan pair its separating planes used. reference: (3,) p_d(t_k) with the agent's
    offset, m.
    """

    thrust: float
    virtual: np.ndarray
    setpoint: np.ndarray
    plan: np.ndarray
    altitude: MPCOutcome
    planar: MPCOutcome
    n_agent_rows: int
    n_obstacle_rows: int
    plan_steps: dict[int, int] = field(default_factory=dict)
    reference: np.ndarray | None = None

    @property
    def attitude(self) -> tuple[float, float, float, float]:
        """(f_t N, phi_d, theta_d, psi_d rad): collective thrust and attitude set-point, NED/FRD."""
        phi, theta, psi = (float(v) for v in self.setpoint)
        return float(self.thrust), phi, theta, psi

    def to_zup(self) -> tuple[float, np.ndarray]:
        """(f_t N, quaternion (x, y, z, w)): the thrust (along the FLU body's +z) and the attitude
        set-point as a body-to-world quaternion in a z-up world (R_zup = D R_NED D)."""
        from ..observation import FLIP, quaternion_from_rotation, rotation_from_euler

        rot = FLIP[:, None] * rotation_from_euler(*(float(v) for v in self.setpoint)) * FLIP[None, :]
        return float(self.thrust), quaternion_from_rotation(rot)


class AvoidanceRows(NamedTuple):
    """One step's avoidance rows (:meth:`AgentController.constraints`): keep-outs (paper formulation)
    or half-spaces (safe), the plan step s used per neighbour, and the rows of kind AGENT and OBSTACLE."""

    keep: KeepOuts
    half: HalfSpaces
    plan_steps: dict[int, int]
    n_agent: int
    n_obstacle: int


#: State indices as plain ints (NumPy indexes ~4x faster with an int than with an IntEnum member).
_Z, _PHI, _THETA, _PSI = int(S.Z), int(S.PHI), int(S.THETA), int(S.PSI)

#: Braking rows assume this fraction of the hover thrust (the altitude MPC may lower the thrust).
BRAKING_THRUST = 0.75


class AgentController:
    """The distributed controller of agent ``agent_id``."""

    def __init__(self, agent_id: int, scenario: Scenario, vehicle: Vehicle, solver: str | None = None) -> None:
        self.id = agent_id
        self.scenario = scenario
        self.vehicle = vehicle
        self.ts = scenario.dt
        kind = (solver or scenario.simulation.solver.value)
        qp_solver = make_solver(kind)
        self.altitude = AltitudeMPC(scenario.altitude_mpc, self.ts, vehicle, qp_solver)
        n, m = len(scenario.agents), len(scenario.obstacles)  # what a row can be about, per Kind (HalfSpaces.source)
        self.planar = PlanarMPC(scenario.planar_mpc, scenario.avoidance, self.ts, vehicle, qp_solver, (n, m, 2 * m))
        self.pid = AttitudePID(scenario.attitude, self.ts / scenario.attitude.rate_multiple)
        self.reference = Reference(scenario.reference, offset=scenario.agents[agent_id].offset)
        self.hp_z = scenario.altitude_mpc.prediction_horizon
        self.hp = scenario.planar_mpc.prediction_horizon
        self._ref_len = max(self.hp_z, self.hp) + 1  # reference at k..k+max(Hp_z, Hp): record, both MPCs
        self._velocity: tuple[Observation, np.ndarray] | None = None  # update's v_I, for message
        self.thrust = vehicle.hover_thrust  # f_t(k-1): start at hover thrust
        self.virtual = np.zeros(2)  # [u_x, u_y](k-1)
        self.virtual_nominal = np.zeros(2)  # the same in hover-thrust units (thrust compensation)
        self.setpoint = np.zeros(3)
        self.plan: np.ndarray | None = None  # own previous plan (Hp+1, 3)
        self._plan_buffer: np.ndarray | None = None  # self.plan with room for its message's header
        self._unsent = False  # whether _plan_buffer holds a plan not yet sent (message makes it read-only)
        self.last_message: PlanMessage | None = None  # what this agent broadcast last
        self.history: dict[int, PlanMessage] = PlanHistory()  # own recent broadcasts, by step (and plans held)
        self.failed = False
        av, pl = scenario.avoidance, scenario.planar_mpc
        self.tightening = Tightening(av.margin, av.margin_growth, av.margin_growth_steps)
        a_max = pl.input_bound * scenario.altitude_mpc.thrust_bound / vehicle.mass
        self.deviation = DeviationBound(a_max, self.ts)
        g = vehicle.gravity
        self.braking = Braking(
            decel=BRAKING_THRUST * pl.input_bound * g, jerk=g * pl.delta_bound / self.ts, lag=pl.attitude_lag
        )
        self.crossing = crossing_rule(self.braking) if av.crossing_rule else NO_CROSSING  # [avoidance] crossing_rule
        self._cascade = Cascade(self) if Cascade.usable(self) else None

    def _linearization_points(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Own previous plan shifted to steps k+1..k+Hp (last point held); at k=0 a straight line."""
        hp, plan = self.hp, self.plan
        if plan is None:
            return position + np.outer(np.arange(1, hp + 1) * self.ts, velocity)
        out = np.empty((hp, 3))  # rows 2..Hp of the plan (Hp + 1 rows: handshake and update), then Hp again
        out[:-1], out[-1] = plan[2:], plan[-1]
        return out

    def constraints(self, obs: Observation, inbox: dict[int, PlanMessage], around: np.ndarray) -> AvoidanceRows:
        """Avoidance rows for this step: keep-out spheres (paper, eqs. 20-21, linearised by the
        planar MPC) or separating and tangent planes (safe formulation). Neighbours without a usable
        plan (lost, delayed, failed) but within sensing range are kept out as moving spheres.
        Also returns, per neighbour covered by a separating plane, the step of the plan pair used."""
        av, r = self.scenario.avoidance, self.vehicle.radius
        if av.formulation is Formulation.PAPER:
            agents = neighbour_keepouts(obs.step, inbox, self.hp, r, av.margin)
            obstacles = obstacle_keepouts(obs.obstacles, self.hp, self.ts, r, av.margin)
            unheard = sensed_agent_keepouts(obs.neighbours.without(inbox), self.hp, self.ts, r, self.tightening,
                                            self.deviation)
            keep = KeepOuts.concat([agents, obstacles, unheard])
            return AvoidanceRows(keep, HalfSpaces.empty(), {}, len(agents) + len(unheard), len(obstacles))
        planes, covered = separating_planes(obs.step, self.history, inbox, self.hp, self.tightening, self.deviation,
                                            crossing=self.crossing)
        unplanned = obs.neighbours.without(covered)
        if not len(unplanned) and not obs.obstacles:  # the usual case: planes only
            return AvoidanceRows(KeepOuts.empty(), planes, covered, len(planes), 0)
        obstacles = obstacle_planes(obs.obstacles, around, self.ts, r, self.tightening)
        sensed = sensed_planes(unplanned, around, self.ts, r, self.tightening, self.deviation)
        parts = [planes, obstacles, sensed]
        if av.braking_rows and self.plan is not None:
            parts.append(braking_planes(obs.obstacles, self.plan[-3:], self.hp, self.ts, r, self.tightening,
                                        self.braking))
        return AvoidanceRows(KeepOuts.empty(), HalfSpaces.concat(parts), covered, len(planes) + len(sensed),
                             len(obstacles))

    def fail(self, state: np.ndarray) -> None:
        """From now on: silent, and holding the position it has (a hover at it), avoiding nothing."""
        self.failed = True
        self.reference = Reference(HoverReference(type="hover", position=tuple(float(v) for v in state[POS])))

    def update(self, obs: Observation, inbox: dict[int, PlanMessage]) -> AgentCommand:
        """One MPC step: altitude first, then x-y with this step's thrust (Sec. III-D)."""
        state = obs.state
        vel = self._inertial_velocity(obs)
        # the references at k..k+max(Hp_z, Hp) once; row 0 is recorded, each MPC takes the next Hp
        ref_p, ref_v = self.reference.on_grid(obs.time, self.ts, self._ref_len)
        ref_now, ref_p, ref_v = ref_p[0], ref_p[1:], ref_v[1:]
        if self._cascade is not None:  # the safe formulation's step in one compiled call (cascade.py)
            command = self._cascade.update(obs, inbox, vel, ref_now, ref_p, ref_v)
            if command is not None:
                return command
        hz, hp = self.hp_z, self.hp
        alt = self.altitude.update(
            state[_Z], vel[2], state[_PHI], state[_THETA], self.thrust, ref_p[:hz, 2], ref_v[:hz, 2],
        )
        thrust = float(alt.u[0])
        z_plan = _fit_horizon(alt.positions, hp)
        ref_p, ref_v = ref_p[:hp, :2], ref_v[:hp, :2]
        around = self._linearization_points(state[POS], vel)
        around[:, 2] = z_plan
        if self.failed:
            keep, half, plan_steps, n_agent, n_obstacle = KeepOuts.empty(), HalfSpaces.empty(), {}, 0, 0
        else:
            keep, half, plan_steps, n_agent, n_obstacle = self.constraints(obs, inbox, around)
        u_prev, u_meas, gain_thrust, input_bound = self._planar_inputs(state, thrust)
        pl = self.planar.update(state[POS][:2], vel[:2], gain_thrust, u_prev, ref_p, ref_v, z_plan, keep, half, around,
                                u_meas, input_bound=input_bound)
        return self._command(state, thrust, alt, pl, n_agent, n_obstacle, plan_steps, ref_now)

    def _planar_inputs(self, state: np.ndarray, thrust: float) -> tuple:
        """The x-y MPC's u(k-1), realised u (11a-b), the thrust of its gain and its input bound.

        With thrust compensation it decides in hover-thrust units (u_n = u f_t / (m g)), so the
        x-y model's gain -Ts f_t/m is the constant -Ts g and plans stay valid when the thrust
        changes; :meth:`_command` applies u = u_n m g / f_t(k), within |u| <= input_bound. The
        bound in those units is input_bound f_t(k) / (m g) (:func:`~.cascade.cascade_step` makes
        the same inputs inside its call)."""
        realised = np.array(virtual_from_attitude(state[_PHI], state[_THETA], state[_PSI]))
        if not self.scenario.planar_mpc.thrust_compensation:
            return self.planar_u_prev, realised, thrust, None
        hover = self.vehicle.hover_thrust
        return (self.planar_u_prev, realised * (self.thrust / hover), hover,
                self.scenario.planar_mpc.input_bound * thrust / hover)

    @property
    def planar_u_prev(self) -> np.ndarray:
        """The x-y MPC's own u(k-1): in hover-thrust units with thrust compensation, else the
        input applied (both paths of :meth:`update` start from it)."""
        return self.virtual_nominal if self.scenario.planar_mpc.thrust_compensation else self.virtual

    def _command(self, state: np.ndarray, thrust: float, alt: MPCOutcome, pl: MPCOutcome, n_agent: int,
                 n_obstacle: int, plan_steps: dict[int, int], ref_now: np.ndarray) -> AgentCommand:
        """The step's command from the two MPCs' outcomes; the agent's plan (for its message) and
        the inputs it holds until the next step."""
        u_x, u_y = pl.u.tolist()
        if self.scenario.planar_mpc.thrust_compensation:  # back from hover-thrust units (_planar_inputs)
            u_x, u_y = from_hover_units(u_x, u_y, self.vehicle.hover_thrust, thrust,
                                        self.scenario.planar_mpc.input_bound)
            applied = np.array([u_x, u_y])
        else:
            applied = pl.u
        setpoint = np.array([*attitude_setpoint(u_x, u_y, state[_PSI]), 0.0])  # psi_d = 0 (paper, Sec. IV-A)
        buffer = plan_buffer(pl.positions.shape[0] + 1)  # the message is made in it
        buffer[2], buffer[3:] = state[POS], pl.positions
        return self._commit(thrust, applied, setpoint, buffer, alt, pl, n_agent, n_obstacle, plan_steps, ref_now)

    def _commit(self, thrust: float, applied: np.ndarray, setpoint: np.ndarray, buffer: np.ndarray, alt: MPCOutcome,
                pl: MPCOutcome, n_agent: int, n_obstacle: int, plan_steps: dict[int, int],
                ref_now: np.ndarray) -> AgentCommand:
        """The step's command, and what the agent holds until the next step: f_t(k), the input
        applied, the x-y MPC's own u(k) (in hover-thrust units with thrust compensation), the
        set-point and the plan (at ``buffer[2:]``, where its message is made)."""
        if self.scenario.planar_mpc.thrust_compensation:
            self.virtual_nominal = pl.u
        self.thrust, self.virtual, self.setpoint, self._plan_buffer = thrust, applied, setpoint, buffer
        self._unsent = True
        self.plan = plan = buffer[2:]
        return AgentCommand(thrust, applied, setpoint, plan, alt, pl, n_agent, n_obstacle, plan_steps, ref_now)

    def message(self, obs: Observation) -> PlanMessage:
        """The plan to broadcast after :meth:`update`."""
        vel = self._inertial_velocity(obs)
        if self._unsent:  # the plan update made, not yet sent
            self._unsent = False
            return self._remember(PlanMessage.in_buffer(self.id, obs.step, obs.time, self._plan_buffer, vel,
                                                        self.vehicle.radius))
        return self._remember(PlanMessage(self.id, obs.step, obs.time, self.plan, vel, self.vehicle.radius))

    def _inertial_velocity(self, obs: Observation) -> np.ndarray:
        """v_I of the observation: as reported, or computed once (``update`` and ``message`` share it)."""
        if obs.velocity is not None:
            return obs.velocity
        seen = self._velocity
        if seen is None or seen[0] is not obs:
            seen = self._velocity = (obs, inertial_velocities(obs.state[None, :])[0])
        return seen[1]

    def _remember(self, message: PlanMessage) -> PlanMessage:
        """Keep the broadcast (and the last few) for planes built from delayed neighbour plans."""
        self.last_message = message
        self.history[message.step] = message
        self.history.pop(message.step - MAX_PLAN_AGE - 2, None)
        return message

    def initial_message(self, state: np.ndarray) -> PlanMessage:
        """Handshake before step 0: a plan that holds the start position (made at step -1).

        Starts are validated to be at least 2 r_ag apart, so these plans are separated and the
        first separating planes are feasible.
        """
        self.plan = np.tile(state[POS], (self.hp + 1, 1))
        return self._remember(PlanMessage(self.id, -1, -self.ts, self.plan, np.zeros(3), self.vehicle.radius))

    def attitude_torque(self, state: np.ndarray) -> np.ndarray:
        """Inner loop: torques (3,) for the current set-point."""
        rates = euler_rates(state[None, :])[0]
        return self.pid.update(state[ANG], rates, self.setpoint)


def _fit_horizon(values: np.ndarray, horizon: int) -> np.ndarray:
    """Truncate, or extend by holding the last value, to ``horizon`` entries."""
    if values.size >= horizon:
        return values[:horizon].copy()
    return np.concatenate((values, np.full(horizon - values.size, values[-1])))
