"""One agent's distributed controller, for any simulator or vehicle: the public contract.

A :class:`Controller` is agent i's cascade (paper, Fig. 1): the altitude and x-y LAMPCs at the
control rate Ts, and the attitude PID at Ts / rate_multiple. It knows its own state, what its
sensors report and the plans its :class:`~swarmpc.Transport` delivered; it talks to the other
agents only through that transport. Its contract::

    ctrl = Controller(scenario, i, transport)
    ctrl.start(state0)                 # announces the initial plan (the handshake before step 0)
    # (the loop calls transport.end_step() once every agent has started or stepped)
    for k in 0, 1, 2, ...:
        cmd = ctrl.step(observation_k) # reads the inbox, runs both MPCs, publishes the new plan
        for _ in range(ctrl.rate_multiple):
            torque = ctrl.torque(state, ctrl.inner_dt)   # or fly cmd.attitude with your own loop

What the loop around the controllers owns: the transport's clock (``end_step`` once all agents
have started, then once per step), the plant and its wind, the sensors (the obstacles and
vehicles each observation reports), and the scenario's ``[[failures]]`` (call :meth:`fail` at
their time) and ``[communication]`` table (choose the transport: ``LinkModelTransport(n,
scenario.communication)`` models it in one process).

Breaking it raises :class:`ContractError` at once: stepping before :meth:`start`, a step out
of order (k must go 0, 1, 2, ...), a torque before the first step or more than
``rate_multiple`` torques per step; a state of the wrong shape, a non-finite value or a dt that
is not the attitude loop's raises :class:`ValueError`.
"""

from __future__ import annotations

import math

import numpy as np

from .control.agent import AgentCommand, AgentController
from .coordination.transport import Transport
from .dynamics.vehicle import vehicle_of
from .observation import Observation, state_vector
from .reference import Reference
from .scenario import Scenario, parse_scenario
from .scenario.schema import ReferenceConfig

#: a dt within this relative tolerance of Ts / rate_multiple is the attitude loop's
DT_TOLERANCE = 1e-9


class ContractError(RuntimeError):
    """A controller was driven against its contract (see :mod:`swarmpc.controller`)."""


class Controller:
    """Agent ``agent``'s controller for ``scenario`` (its vehicle, tuning, reference and
    avoidance settings; the agent's ``offset``), talking through ``transport``.

    ``solver``: "daqp" (default: the scenario's) or "slsqp". Use :meth:`from_parts` to build one
    without writing a whole scenario.
    """

    def __init__(self, scenario: Scenario, agent: int, transport: Transport, *, solver: str | None = None) -> None:
        if not 0 <= int(agent) < len(scenario.agents):
            raise ValueError(f"agent must be in 0..{len(scenario.agents) - 1}, got {agent}")
        self.scenario = scenario
        self.id = int(agent)
        self.transport = transport
        self.vehicle = vehicle_of(scenario)
        self._agent = AgentController(self.id, scenario, self.vehicle, solver)
        self.ts = scenario.dt
        self.rate_multiple = scenario.attitude.rate_multiple
        self.inner_dt = self.ts / self.rate_multiple
        self._next_step: int | None = None  # None: not started
        self._torques_left = 0
        self.last_command: AgentCommand | None = None

    @classmethod
    def from_parts(cls, reference: dict, transport: Transport, *, agent: int = 0, starts=((0.0, 0.0, 0.0),),
                   offset=(0.0, 0.0, 0.0), dt: float = 0.02, **tables) -> "Controller":
        """A controller from its parts: ``reference`` (a ``[reference]`` table as a dict, e.g.
        ``{"type": "hover", "position": [0, 0, -2]}``), the swarm's ``starts`` (one (3,) NED
        position per agent, m; agent ``agent``'s ``offset``), Ts ``dt`` s, and any other scenario
        tables as keyword arguments (``vehicle={"mass": 1.2}``, ``planar_mpc={...}``,
        ``avoidance={...}``, ``preset="paper"``), validated like a scenario file."""
        agents = [{"start": list(map(float, s))} for s in starts]
        if not 0 <= agent < len(agents):
            raise ValueError(f"agent must be in 0..{len(agents) - 1}, got {agent}")
        agents[agent]["offset"] = list(map(float, offset))
        data = {"name": "controller", "duration": 3600.0, "dt": dt, "reference": reference, "agents": agents,
                **tables}
        return cls(parse_scenario(data, "Controller.from_parts"), agent, transport)

    # -- the contract ----------------------------------------------------------------------------
    @property
    def started(self) -> bool:
        return self._next_step is not None

    @property
    def plan(self) -> np.ndarray | None:
        """The last plan made (Hp+1, 3), m (row 0 the position it was made at), or None."""
        return self._agent.plan

    def start(self, state) -> None:
        """Announce the initial plan (holding the start position of ``state`` (12,)) on the
        transport: the handshake before step 0, which gives step 0 its avoidance rows."""
        if self.started:
            raise ContractError(f"agent {self.id}: start() called twice")
        state = state_vector(state)
        self.transport.publish(self._agent.initial_message(state))
        self._next_step = 0

    def step(self, observation: Observation) -> AgentCommand:
        """One MPC step k = ``observation.step``: read the inbox, solve the altitude then the x-y
        MPC (Sec. III-D), publish the new plan, and return the command."""
        if not self.started:
            raise ContractError(f"agent {self.id}: step() before start(): call start(state) once first; "
                                "it announces the initial plan the other agents' step 0 needs")
        if not isinstance(observation, Observation):
            raise TypeError(f"step() takes a swarmpc.Observation, not {type(observation).__name__}")
        if observation.step != self._next_step:
            raise ContractError(f"agent {self.id}: step {observation.step} out of order: expected step "
                                f"{self._next_step} (steps go 0, 1, 2, ... one per Ts = {self.ts} s)")
        state_vector(observation.state)
        inbox = self.transport.receive(self.id)
        command = self._agent.update(observation, inbox)
        if not self._agent.failed:  # a failed agent is silent
            self.transport.publish(self._agent.message(observation))
        self._next_step += 1
        self._torques_left = self.rate_multiple
        self.last_command = command
        return command

    def torque(self, state, dt: float) -> np.ndarray:
        """The attitude PID (eq. 19): body torques (3,) N m (FRD) toward the last step's attitude
        set-point, advancing its integral by ``dt``, which must be Ts / rate_multiple
        (:attr:`inner_dt`). At most ``rate_multiple`` calls per MPC step."""
        if self.last_command is None:
            raise ContractError(f"agent {self.id}: torque() before the first step()")
        if not math.isclose(float(dt), self.inner_dt, rel_tol=DT_TOLERANCE, abs_tol=0.0):
            raise ValueError(f"agent {self.id}: torque() dt = {dt} s, but the attitude loop runs at "
                             f"Ts / rate_multiple = {self.inner_dt} s")
        if self._torques_left <= 0:
            raise ContractError(f"agent {self.id}: more than rate_multiple = {self.rate_multiple} torque() calls "
                                "in one MPC step: call step() first")
        self._torques_left -= 1
        return self._agent.attitude_torque(state_vector(state))

    def set_reference(self, reference: dict | ReferenceConfig, offset=None) -> None:
        """Follow another reference from the next step on (a ``[reference]`` table or its model;
        ``offset`` (3,) m, default the agent's)."""
        if isinstance(reference, dict):
            data = self.scenario.model_dump(mode="json")
            data["reference"] = reference
            reference = parse_scenario(data, "set_reference").reference
        off = self.scenario.agents[self.id].offset if offset is None else tuple(map(float, offset))
        self._agent.reference = Reference(reference, offset=off)

    def fail(self, state) -> None:
        """From now on silent, holding the position of ``state`` (as ``[[failures]]`` does)."""
        self._agent.fail(state_vector(state))
