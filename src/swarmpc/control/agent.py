"""One agent's cascade (paper, Fig. 1): altitude LAMPC -> x-y LAMPC -> set-points -> attitude PID.

An agent knows its own state, the obstacles its sensor reports and the plans it received;
nothing else. ``update`` runs once per MPC step, ``attitude_torque`` once per inner-loop step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..coordination.avoidance import (
    Braking,
    DeviationBound,
    Tightening,
    NO_CROSSING,
    crossing_rule,
    neighbour_keepouts,
    obstacle_keepouts,
    sensed_agent_keepouts,
    separating_planes,
)
from ..coordination.constraints import HalfSpaces, KeepOuts
from ..coordination.messages import PlanMessage
from ..coordination.window import PlanHistory, PlanWindow
from ..dynamics.rigid_body import euler_rates, inertial_velocities
from ..dynamics.state import ANG, POS
from ..dynamics.vehicle import Vehicle
from ..observation import Observation
from ..reference import Reference
from ..scenario.schema import Formulation, HoverReference, Scenario
from .altitude import AltitudeMPC, MPCOutcome
from .attitude import AttitudePID
from .cascade import Cascade
from .deadlock import DeadlockResolver
from .reference_step import ReferenceStep
from .planar import PlanarMPC
from .qp import make_solver
from ..kernels.cascade import safe_row_constants
from ..kernels.safe_rows import safe_rows, stacked_obstacles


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


REST_PLAN = 0.05  # m: a neighbour whose plan moves less than this from its first to its last point rests


class AvoidanceRows(NamedTuple):
    """One step's avoidance rows (:meth:`AgentController.constraints`): keep-outs (paper formulation)
    or half-spaces (safe), the plan step s used per neighbour, and the rows of kind AGENT and OBSTACLE."""

    keep: KeepOuts
    half: HalfSpaces
    plan_steps: dict[int, int]
    n_agent: int
    n_obstacle: int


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
        # own recent broadcasts, by step, and the plans held (the plan window)
        self.history = PlanHistory(PlanWindow(agent_id, len(scenario.agents), self.hp + 1))
        self.failed = False
        av, pl = scenario.avoidance, scenario.planar_mpc
        self.tightening = Tightening(av.margin, av.margin_growth, av.margin_growth_steps)
        a_max = pl.input_bound * scenario.altitude_mpc.thrust_bound / vehicle.mass
        self.deviation = DeviationBound(a_max, self.ts)
        self.braking = Braking.of(pl, vehicle.gravity, self.ts)
        self.crossing = crossing_rule(self.braking) if av.crossing_rule else NO_CROSSING  # [avoidance] crossing_rule
        self.deadlock = DeadlockResolver(scenario.deadlock) if scenario.deadlock.enabled else None  # [deadlock]
        self._cascade = Cascade(self)  # the step with DAQP's C path
        self._reference = ReferenceStep(self)  # the step with any other solver object

    def constraints(self, obs: Observation, inbox: dict[int, PlanMessage], around: np.ndarray) -> AvoidanceRows:
        """Avoidance rows for this step: keep-out spheres (paper, eqs. 20-21, linearised by the
        planar MPC) or separating and tangent planes (safe formulation). Neighbours without a usable
        plan (lost, delayed, failed) but within sensing range are kept out as moving spheres.
        Also returns, per neighbour covered by a separating plane, the step of the plan pair used."""
        av = self.scenario.avoidance
        if av.formulation is Formulation.PAPER:
            keep, n_agent, n_obstacle = self.paper_keepouts(obs, inbox)
            return AvoidanceRows(keep, HalfSpaces.empty(), {}, n_agent, n_obstacle)
        planes, covered = separating_planes(obs.step, self.history, inbox, self.hp, self.tightening, self.deviation,
                                            crossing=self.crossing)
        sensed = obs.neighbours
        unplanned = np.array([j not in covered for j in sensed.agents.tolist()], dtype=bool)
        if not unplanned.any() and not obs.obstacles:  # the usual case: planes only
            return AvoidanceRows(KeepOuts.empty(), planes, covered, len(planes), 0)
        # the obstacles', the unheard vehicles' and the braking rows after the planes, as the compiled
        # step joins them (the same kernel)
        fields = (planes.step, planes.normal, planes.offset, planes.kind, planes.lead, planes.source)
        rows, n_sensed, n_obstacle = safe_rows(fields, unplanned, sensed.agents, sensed.positions, sensed.velocities,
                                               sensed.radius, stacked_obstacles(obs.obstacles), around,
                                               self.plan[-3:],
                                               safe_row_constants(self._cascade.plane_consts, self.ts, self.hp))
        return AvoidanceRows(KeepOuts.empty(), HalfSpaces(*rows), covered, len(planes) + n_sensed, n_obstacle)

    def paper_keepouts(self, obs: Observation, inbox: dict[int, PlanMessage]) -> tuple[KeepOuts, int, int]:
        """The paper formulation's rows (eqs. 20-21): keep-out spheres around the neighbours' plans,
        the sensed obstacles and the neighbours sensed but unheard; and how many are about agents
        and about obstacles. The x-y MPC linearises them around its previous plan."""
        av, r = self.scenario.avoidance, self.vehicle.radius
        agents = neighbour_keepouts(obs.step, inbox, self.hp, r, av.margin)
        obstacles = obstacle_keepouts(obs.obstacles, self.hp, self.ts, r, av.margin)
        unheard = sensed_agent_keepouts(obs.neighbours.without(inbox), self.hp, self.ts, r, self.tightening,
                                        self.deviation)
        return KeepOuts.concat([agents, obstacles, unheard]), len(agents) + len(unheard), len(obstacles)

    def fail(self, state: np.ndarray) -> None:
        """From now on: silent, and holding the position it has (a hover at it), avoiding nothing."""
        self.failed = True
        self.deadlock = None
        self.reference = Reference(HoverReference(type="hover", position=tuple(float(v) for v in state[POS])))

    def update(self, obs: Observation, inbox: dict[int, PlanMessage]) -> AgentCommand:
        """One MPC step: altitude first, then x-y with this step's thrust (Sec. III-D): with DAQP in
        one compiled call (:class:`~.cascade.Cascade`), with any other solver object through the
        reference step (:class:`~.reference_step.ReferenceStep`)."""
        vel = self._inertial_velocity(obs)
        # the references at k..k+max(Hp_z, Hp) once; row 0 is recorded, each MPC takes the next Hp
        ref_p, ref_v = self.reference.on_grid(obs.time, self.ts, self._ref_len)
        ref_now, ref_p, ref_v = ref_p[0], ref_p[1:], ref_v[1:]
        if self.deadlock is not None:  # a yield point or a detour's carrot instead of the goal
            ref_p, ref_v = self.deadlock.reference(obs.time, obs.state[POS], vel, ref_p, ref_v,
                                                   *self._neighbour_positions(obs, inbox))
        if self.plan is None:
            raise RuntimeError(f"agent {self.id}: update before its initial plan (initial_message)")
        step = self._cascade if self._cascade.usable() else self._reference
        return step.update(obs, inbox, vel, ref_now, ref_p, ref_v)

    def _neighbour_positions(self, obs: Observation, inbox: dict[int, PlanMessage]) -> tuple[np.ndarray, np.ndarray]:
        """(M, 2) m: the ends of the plans received and the sensed positions of the unheard; (M,)
        bool: which plan to stay where they are (a plan moving less than REST_PLAN; the unheard: no)."""
        plans = [m.positions for j, m in inbox.items() if j != self.id]
        unheard = obs.neighbours.without(inbox)
        where = np.array([q[-1, :2] for q in plans] + [p[:2] for p in unheard.positions], dtype=float).reshape(-1, 2)
        resting = [float(np.hypot(*(q[-1, :2] - q[0, :2]))) < REST_PLAN for q in plans]
        return where, np.array(resting + [False] * len(unheard.positions), dtype=bool)

    @property
    def planar_u_prev(self) -> np.ndarray:
        """The x-y MPC's own u(k-1): in hover-thrust units with thrust compensation, else the
        input applied (both paths of :meth:`update` start from it)."""
        return self.virtual_nominal if self.scenario.planar_mpc.thrust_compensation else self.virtual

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
                                                        self.vehicle.radius, self.history.heard()))
        return self._remember(PlanMessage(self.id, obs.step, obs.time, self.plan, vel, self.vehicle.radius,
                                          heard=self.history.heard()))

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
        self.history.remember(message)
        return message

    def initial_message(self, state: np.ndarray) -> PlanMessage:
        """Handshake before step 0: a plan that holds the start position (made at step -1).

        Starts are validated to be at least 2 r_ag apart, so these plans are separated and the
        first separating planes are feasible.
        """
        self.plan = np.tile(state[POS], (self.hp + 1, 1))
        return self._remember(PlanMessage(self.id, -1, -self.ts, self.plan, np.zeros(3), self.vehicle.radius,
                                          heard=self.history.heard()))

    def attitude_torque(self, state: np.ndarray) -> np.ndarray:
        """Inner loop: torques (3,) for the current set-point."""
        rates = euler_rates(state[None, :])[0]
        return self.pid.update(state[ANG], rates, self.setpoint)
