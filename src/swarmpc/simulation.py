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
from dataclasses import dataclass, fields

import numpy as np

from .control.altitude import Fallback
from .control.attitude import AttitudePID
from .control.qp import QPStatus
from .coordination.transport import LinkModelTransport, Transport
from .dynamics.compiled import plant_arrays
from .dynamics.integrators import Integrator, PlantInputs, plant_step
from .dynamics.rigid_body import inertial_velocities
from .dynamics.state import POS, STATE_DIM
from .dynamics.vehicle import Vehicle
from .inner_loop import pid_rk4_substeps, pid_step
from .metrics import compute_metrics
from .result import SimulationResult, SolverLog
from .scenario import Scenario
from .hosts import AgentInput, Fleet, Snapshot
from .world import World

_STATUS = {QPStatus.OPTIMAL: 0, QPStatus.INFEASIBLE: 1, QPStatus.FAILED: 2}
_FALLBACK = {Fallback.NONE: 0, Fallback.SOFT: 1, Fallback.HOLD: 2}  # by member: Enum.value is a slow property
_NO_WIND = np.zeros((0, 3))
_LOG_FIELDS = ("altitude_status", "altitude_fallback", "altitude_time", "planar_status", "planar_fallback",
               "planar_time", "planar_slack", "planar_near_slack", "agent_rows", "obstacle_rows")


@dataclass(frozen=True)
class _Recording:
    """The recorded signals, allocated for all K+1 steps: (K+1, N, ...) arrays (as in the result)."""

    states: np.ndarray
    reference: np.ndarray
    thrust: np.ndarray
    virtual: np.ndarray
    setpoint: np.ndarray
    plans: np.ndarray
    sensed: np.ndarray
    plan_steps: np.ndarray


def vehicle_of(scenario: Scenario) -> Vehicle:
    """The plant's parameters (Table I, plus the wind table's drag when there is wind)."""
    v = scenario.vehicle
    drag = scenario.wind.drag if scenario.wind is not None else 0.0
    return Vehicle(mass=v.mass, arm_length=v.arm_length, radius=v.radius, inertia=v.inertia, gravity=v.gravity,
                   drag=drag)


class Simulation:
    """Configure, then :meth:`step` or :meth:`run`.

    ``workers``: processes the agents' controllers run in (default ``[simulation] workers``, 1);
    any number gives the same run (:mod:`.hosts`). :meth:`run` stops them at the end; after
    stepping by hand, call ``fleet.close()`` (or let the simulation be garbage-collected).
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
        fleet=None,
    ) -> None:
        self.scenario = scenario
        self.vehicle = vehicle_of(scenario)
        self.integrator = Integrator(integrator or scenario.simulation.integrator.value)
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
        self._allocate()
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

    def _allocate(self) -> None:
        steps, n, m = self.scenario.steps + 1, self.n, self.world.radii.size
        hp = self.scenario.planar_mpc.prediction_horizon
        self._rec = _Recording(
            states=np.zeros((steps, n, STATE_DIM)),
            reference=np.zeros((steps, n, 3)),
            thrust=np.zeros((steps, n)),
            virtual=np.zeros((steps, n, 2)),
            setpoint=np.zeros((steps, n, 3)),
            plans=np.zeros((steps, n, hp + 1, 3)),
            sensed=np.zeros((steps, n, m), dtype=bool),
            plan_steps=np.full((steps, n, n), -1, dtype=np.int32),
        )
        self._log = SolverLog.allocate(steps, n)
        self._log_columns = tuple(getattr(self._log, name) for name in _LOG_FIELDS)  # what _record writes, per step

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
        self._rec.states[k] = states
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
        delay = getattr(transport, "delay_steps", None)  # plans older than this can no longer arrive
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
        rec = self._rec
        thrust, setpoint, reference, virtual, plans, plan_steps = (rec.thrust[k], rec.setpoint[k], rec.reference[k],
                                                                   rec.virtual[k], rec.plans[k], rec.plan_steps[k])
        a_status, a_fallback, a_time, p_status, p_fallback, p_time, slack, near, n_agent, n_obstacle = (
            column[k] for column in self._log_columns)
        for i, cmd in enumerate(cmds):
            thrust[i], setpoint[i] = cmd.thrust, cmd.setpoint
            reference[i] = cmd.reference  # offsets; a failed agent's hold
            virtual[i], plans[i] = cmd.virtual, cmd.plan
            if cmd.plan_steps:  # per item: cheaper than a fancy assignment up to many dozens
                row = plan_steps[i]
                for j, s in cmd.plan_steps.items():
                    row[j] = s
            alt, pl = cmd.altitude, cmd.planar
            a_status[i], a_fallback[i], a_time[i] = _STATUS[alt.status], _FALLBACK[alt.fallback], alt.solve_time
            p_status[i], p_fallback[i], p_time[i] = _STATUS[pl.status], _FALLBACK[pl.fallback], pl.solve_time
            slack[i], near[i] = pl.slack, pl.near_slack
            n_agent[i], n_obstacle[i] = cmd.n_agent_rows, cmd.n_obstacle_rows
        self._thrust[:] = thrust
        self._setpoint[:] = setpoint
        if masks.size:
            rec.sensed[k] = masks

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
        if self.integrator is Integrator.RK4:  # one compiled call: PID + RK4, all sub-steps, all agents
            finite = pid_rk4_substeps(states, thrust, setpoints, integral, kp, ki, kd, dt_pid, i_lim, t_lim, sub,
                                      *self._plant, _NO_WIND if wind is None else wind, wind is not None)
        else:  # SciPy RK45 per sub-step; one solver for the run, the step size carried (RK45Plant)
            plant = self.__dict__.get("_rk45_plant")
            if plant is None:
                from .dynamics.rk45_plant import RK45Plant

                plant = self._rk45_plant = RK45Plant(self.vehicle)
            for _ in range(sub):
                torque = pid_step(states, setpoints, integral, kp, ki, kd, dt_pid, i_lim, t_lim)
                states = plant_step(states, PlantInputs(thrust, torque, wind), dt_in, self.vehicle, self.integrator,
                                    plant)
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
        steps = self.k
        rec = {f.name: getattr(self._rec, f.name)[:steps] for f in fields(_Recording)}
        t = np.arange(steps) * self.scenario.dt
        log = SolverLog(*(getattr(self._log, f)[:steps] for f in self._log.__dataclass_fields__))
        res = SimulationResult(
            scenario=self.scenario, t=t, **rec,
            obstacle_centers=self.world.centers(t).reshape(steps, -1, 3),
            obstacle_radii=self.world.radii, solver=log, wall_time_s=wall_time_s,
        )
        res.metrics.update(compute_metrics(res))
        return res


def run(scenario: Scenario | str, *, solver: str | None = None, integrator: str | None = None,
        progress: bool = False) -> SimulationResult:
    """Run a scenario (object, built-in name or TOML path) to the end."""
    from .scenario import load_scenario

    sc = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
    return Simulation(sc, solver=solver, integrator=integrator).run(progress=progress)
