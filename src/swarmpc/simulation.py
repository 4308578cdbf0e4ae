"""The closed loop: plant, sensors, agents and transport, stepped at the MPC rate.

Lifecycle (as in do-mpc): configure a :class:`Simulation` from a scenario, then ``step()`` it
(or ``run()`` to the end); the recorded :class:`~swarmpc.result.SimulationResult` is drawn
afterwards. Per control step k:

1. every agent observes its own state and the obstacles within its detection range,
   reads the plans received (made at k-1), runs its MPCs and publishes its new plan;
2. the inner loop runs ``rate_multiple`` times: each agent's PID turns its set-point into
   torques, and the plant integrates all agents over dt / rate_multiple with inputs held;
3. the transport delivers the step's messages.
"""

from __future__ import annotations

import time

import numpy as np

from .control.attitude import AttitudePID
from .coordination.transport import LinkModelTransport, Transport
from .kernels.plant import plant_arrays
from .dynamics.integrators import Integrator, PlantInputs
from .dynamics.plant import Plant, RK4Plant, make_plant
from .dynamics.rigid_body import inertial_velocities
from .dynamics.state import POS, STATE_DIM
from .dynamics.vehicle import vehicle_of
from .kernels.inner_loop import pid_rk4_substeps, pid_step
from .recorder import Recorder
from .result import SimulationResult
from .scenario import Scenario
from .hosts import AgentInput, Fleet, Snapshot
from .world import World

_NO_WIND = np.zeros((0, 3))


class Simulation:
    """Configure, then :meth:`step` or :meth:`run`.

    ``plant``: what the agents fly (:class:`~swarmpc.dynamics.plant.Plant`: all agents' states,
    thrust and torques in, states after dt out); default swarmpc's own for ``integrator``
    (default ``[simulation] integrator``). ``transport``: how plans travel (default the
    ``[communication]`` table's link model). ``workers``: processes the agents' controllers run
    in (default ``[simulation] workers``, 1); any number gives the same run (:mod:`.hosts`).
    :meth:`run` stops them at the end; after stepping by hand, call ``fleet.close()`` (or let the
    simulation be garbage-collected). ``plans=False`` records less (:class:`~.recorder.Recorder`).
    ``fleet``: another host of the controllers with the same calls (:mod:`swarmpc.net`: one
    process per agent, over the network); default a :class:`~.hosts.Fleet` of ``workers``."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        solver: str | None = None,
        integrator: str | None = None,
        transport: Transport | None = None,
        workers: int | None = None,
        plant: Plant | None = None,
        plans: bool = True,
        fleet=None,
    ) -> None:
        self.scenario = scenario
        self.vehicle = vehicle_of(scenario)
        self.integrator = Integrator(integrator or scenario.simulation.integrator.value)
        if plant is not None and not isinstance(plant, Plant):
            raise TypeError(f"plant must have a step(states, inputs, dt) method, not {type(plant).__name__}")
        self.plant = plant if plant is not None else make_plant(self.integrator, self.vehicle)
        self.solver = solver or scenario.simulation.solver.value
        n = len(scenario.agents)
        self.n = n
        self.transport = transport or LinkModelTransport(n, scenario.communication)
        self.fleet = fleet if fleet is not None else Fleet(scenario, self.vehicle, self.solver,
                                                           workers or scenario.simulation.workers)
        self.agents = self.fleet.local  # the controllers in this process (all of them with one worker)
        self.world = World(scenario)
        self._failures = {f.agent: f.time for f in scenario.failures}
        self.states = np.zeros((n, STATE_DIM))
        self.states[:, POS] = np.array([a.start for a in scenario.agents], dtype=float)
        self.k = 0
        self.recorder = Recorder(scenario, self.world, plans)
        pid = AttitudePID(scenario.attitude, scenario.dt / scenario.attitude.rate_multiple)  # one tuning for all
        self._pid = (*(np.tile(g, (n, 1)) for g in (pid.kp, pid.ki, pid.kd)), pid.dt, pid.integral_limit,
                     pid.torque_limit)
        self._integral = np.zeros((n, 3))  # the attitude PIDs' integral states (the inner loop runs here)
        for agent in self.agents:  # the local controllers' PIDs see theirs (rows of it, advanced in place)
            agent.pid.integral = self._integral[agent.id]
        self._plant = plant_arrays(self.vehicle)
        self._thrust = np.full(n, self.vehicle.hover_thrust)  # f_t(k-1) of every agent: the controllers start at hover
        self._setpoint = np.zeros((n, 3))
        self._published = self.fleet.handshake(self.states)  # every agent announces where it is
        for msg in self._published:
            self.transport.publish(msg)
        self.transport.end_step()

    @property
    def time(self) -> float:
        return self.k * self.scenario.dt

    @property
    def done(self) -> bool:
        return self.k > self.scenario.steps

    def step(self) -> None:
        """One control step k: observe, solve, publish, record, then advance the plant (k < K)."""
        k, t = self.k, self.time
        states = self.states
        velocities = inertial_velocities(states)
        detection, local = self.scenario.avoidance.detection_range, len(self.agents)
        # the local controllers' observations here; worker processes make theirs from the snapshot
        observations, masks = self.world.observe(k, t, states, velocities, detection,
                                                 None if local == self.n else range(local))
        if local < self.n:  # every agent's sensed obstacles, for the record
            masks = self.world.sense_all_obstacles(states[:, POS], t, detection)[1]
        observations += [None] * (self.n - local)
        transport, receive = self.transport, self.transport.receive
        failing = self._failing(t)
        inputs = [AgentInput(i, obs, receive(i), i in failing) for i, obs in enumerate(observations)]
        delay = getattr(transport, "max_delay_steps", None)  # plans older than this can no longer arrive
        outputs = self.fleet.step(inputs, self._published, None if delay is None else k - 2 - delay,
                                  Snapshot(k, t, states, velocities))
        published = self._published = [msg for _, msg in outputs if msg is not None]  # a failed agent is silent
        for msg in published:  # publish in agent order, as every agent in turn would
            transport.publish(msg)
        self._record(k, [cmd for cmd, _ in outputs], masks)
        if k < self.scenario.steps:
            self._advance_plant(self.world.wind_at(k, states[:, POS], velocities))
        transport.end_step()
        self.k += 1

    def _failing(self, t: float) -> tuple[int, ...]:
        """Agents whose failure time has come and that have not failed yet."""
        if not self._failures:
            return ()
        failed = self.fleet.failed
        return tuple(i for i, when in self._failures.items() if not failed[i] and when <= t + 1e-9)

    def _record(self, k: int, cmds: list, masks: np.ndarray) -> None:
        """Step k's commands (agent order) into the recording, and the thrust and set-points the
        inner loop holds."""
        self.recorder.record(k, self.states, cmds, masks)
        rec = self.recorder.recording
        self._thrust[:] = rec.thrust[k]
        self._setpoint[:] = rec.setpoint[k]

    def _advance_plant(self, wind: np.ndarray | None = None) -> None:
        """The inner loop (see :mod:`.inner_loop`): every agent's PID and the plant, ``rate_multiple``
        times with inputs held (and ``wind`` (N, 3) m/s, if given, held over the control step).
        The arithmetic is batched over agents, on the vehicles' side: the simulator holds each
        agent's PID integral, its latest thrust and set-point (the controllers may run in other
        processes, see :mod:`.hosts`); the local controllers' PIDs hold views of their rows. With rk45 one
        :class:`~.dynamics.rk45_plant.RK45Plant` serves the whole run: each sub-step starts with
        the step size the previous one proposed (as one continuous ode45 run would)."""
        sub = self.scenario.attitude.rate_multiple
        dt_in = self.scenario.dt / sub
        thrust, setpoints, integral = self._thrust, self._setpoint, self._integral
        kp, ki, kd, dt_pid, i_lim, t_lim = self._pid
        states = np.array(self.states, dtype=float, order="C")
        if wind is not None:
            wind = np.ascontiguousarray(wind, dtype=float).reshape(self.n, 3)
        if type(self.plant) is RK4Plant:  # swarmpc's RK4: PID + RK4, all sub-steps, all agents in one compiled call
            finite = pid_rk4_substeps(states, thrust, setpoints, integral, kp, ki, kd, dt_pid, i_lim, t_lim, sub,
                                      *self._plant, _NO_WIND if wind is None else wind, wind is not None)
        else:  # any plant: the PID, then the plant's step, per sub-interval
            for _ in range(sub):
                torque = pid_step(states, setpoints, integral, kp, ki, kd, dt_pid, i_lim, t_lim)
                states = np.ascontiguousarray(self.plant.step(states, PlantInputs(thrust, torque, wind), dt_in),
                                              dtype=float)
                if states.shape != (self.n, STATE_DIM):
                    raise ValueError(f"the plant returned states of shape {states.shape}, not ({self.n}, {STATE_DIM})")
            finite = np.all(np.isfinite(states))
        self.states = states
        if not finite:
            raise FloatingPointError(f"plant state became non-finite at step {self.k}")

    def run(self, progress: bool = False) -> SimulationResult:
        """Step to the end and return the recorded result (with metrics)."""
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=self.scenario.steps + 1, desc=self.scenario.name, unit="step", leave=False)
        t0 = time.perf_counter()
        while not self.done:
            self.step()
            if bar is not None:
                bar.update(1)
        wall = time.perf_counter() - t0
        if bar is not None:
            bar.close()
        self.fleet.close()  # the run is over: stop any worker processes
        return self.result(wall)

    def result(self, wall_time_s: float = float("nan")) -> SimulationResult:
        """The steps run so far, with the metrics and the guarantee audit."""
        return self.recorder.result(wall_time_s)


def run(scenario: Scenario | str, *, solver: str | None = None, integrator: str | None = None,
        progress: bool = False) -> SimulationResult:
    """Run a scenario (object, built-in name or TOML path) to the end."""
    from .scenario import load_scenario

    sc = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
    return Simulation(sc, solver=solver, integrator=integrator).run(progress=progress)
