"""The recording of a run, from any loop: states and commands in, a :class:`SimulationResult` out.

:class:`~swarmpc.Simulation` records through a :class:`Recorder`, and so can any loop of your
own (another simulator's plant, a hardware log): feed it each control step's states and the
agents' commands, then take :meth:`Recorder.result`. The result has the same metrics and
guarantee audit as ``swarmpc run`` and writes the same run folder (``result.save(dir)``;
``result.plot(dir)`` for the figures; ``swarmpc view DIR`` for the viewer).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from .control.altitude import Fallback
from .control.qp import QPStatus
from .dynamics.state import POS, STATE_DIM
from .metrics import compute_metrics
from .result import PlanPairs, SimulationResult, SolverLog
from .scenario import Scenario
from .world import World

#: how the solver log stores a status and a fallback (SolverLog's docstring)
STATUS_CODE = {QPStatus.OPTIMAL: 0, QPStatus.INFEASIBLE: 1, QPStatus.FAILED: 2}
FALLBACK_CODE = {Fallback.NONE: 0, Fallback.SOFT: 1, Fallback.HOLD: 2}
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
    plan_pairs: PlanPairs | None  # None: not recorded


class Recorder:
    """Records steps k = 0..K of ``scenario`` (K = ``scenario.steps``): call :meth:`record`
    once per control step, in order, then :meth:`result`. ``plans=False`` records less: each
    plan's rows 0..2 only (what the safety audit reads) and no plan pairs (see :mod:`.resources`)."""

    def __init__(self, scenario: Scenario, world: World | None = None, plans: bool = True) -> None:
        self.scenario = scenario
        self.world = world or World(scenario)
        steps, n, m = scenario.steps + 1, len(scenario.agents), self.world.radii.size
        self.n = n
        hp = scenario.planar_mpc.prediction_horizon
        rows = hp + 1 if plans else 3  # (resources.SHORT_PLAN_ROWS)
        self._plan_rows = None if rows == hp + 1 else rows
        self.recording = _Recording(
            states=np.zeros((steps, n, STATE_DIM)),
            reference=np.zeros((steps, n, 3)),
            thrust=np.zeros((steps, n)),
            virtual=np.zeros((steps, n, 2)),
            setpoint=np.zeros((steps, n, 3)),
            plans=np.zeros((steps, n, rows, 3)),
            sensed=np.zeros((steps, n, m), dtype=bool),
            plan_pairs=PlanPairs(steps, n) if plans else None,
        )
        self._log = SolverLog.allocate(steps, n)
        self._log_columns = tuple(getattr(self._log, name) for name in _LOG_FIELDS)
        self.steps = 0  # steps recorded

    def record(self, k: int, states: np.ndarray, commands, sensed: np.ndarray | None = None) -> None:
        """Step k: the vehicles' states (N, 12) at t_k (NED, swarmpc's 12-state) and each agent's
        command (agent order). ``sensed`` (N, M) bool: the obstacles each agent's sensor reported
        (default: those within its detection range, as the simulator's sensor reports them)."""
        if k != self.steps:
            raise ValueError(f"record step {k} out of order: expected step {self.steps}")
        if k > self.scenario.steps:
            raise ValueError(f"record step {k} past the scenario's last step {self.scenario.steps}")
        states = np.asarray(states, dtype=float)
        if states.shape != (self.n, STATE_DIM):
            raise ValueError(f"states must have shape ({self.n}, {STATE_DIM}), got {states.shape}")
        if len(commands) != self.n:
            raise ValueError(f"one command per agent: expected {self.n}, got {len(commands)}")
        rec = self.recording
        rec.states[k] = states
        thrust, setpoint, reference, virtual, plans = (rec.thrust[k], rec.setpoint[k], rec.reference[k],
                                                       rec.virtual[k], rec.plans[k])
        rows = self._plan_rows
        a_status, a_fallback, a_time, p_status, p_fallback, p_time, slack, near, n_agent, n_obstacle = (
            column[k] for column in self._log_columns)
        for i, cmd in enumerate(commands):
            thrust[i], setpoint[i] = cmd.thrust, cmd.setpoint
            reference[i] = cmd.reference  # offsets; a failed agent's hold
            virtual[i], plans[i] = cmd.virtual, cmd.plan if rows is None else cmd.plan[:rows]
            alt, pl = cmd.altitude, cmd.planar
            a_status[i], a_fallback[i], a_time[i] = STATUS_CODE[alt.status], FALLBACK_CODE[alt.fallback], alt.solve_time
            p_status[i], p_fallback[i], p_time[i] = STATUS_CODE[pl.status], FALLBACK_CODE[pl.fallback], pl.solve_time
            slack[i], near[i] = pl.slack, pl.near_slack
            n_agent[i], n_obstacle[i] = cmd.n_agent_rows, cmd.n_obstacle_rows
        if rec.sensed.shape[2]:
            if sensed is None:
                sensed = self.world.sense_all_obstacles(states[:, POS], k * self.scenario.dt,
                                                        self.scenario.avoidance.detection_range)[1]
            rec.sensed[k] = sensed
        if rec.plan_pairs is not None:
            rec.plan_pairs.add(k, [cmd.plan_steps for cmd in commands])
        self.steps = k + 1

    def result(self, wall_time_s: float = float("nan")) -> SimulationResult:
        """The steps recorded so far, with the metrics and the guarantee audit."""
        steps = self.steps
        rec = {f.name: getattr(self.recording, f.name)[:steps] for f in fields(_Recording) if f.name != "plan_pairs"}
        pairs = self.recording.plan_pairs
        rec["plan_pairs"] = None if pairs is None else pairs if steps == pairs.steps else pairs.truncated(steps)
        t = np.arange(steps) * self.scenario.dt
        log = SolverLog(*(getattr(self._log, f.name)[:steps] for f in fields(SolverLog)))
        res = SimulationResult(
            scenario=self.scenario, t=t, **rec,
            obstacle_centers=self.world.centers(t).reshape(steps, -1, 3),
            obstacle_radii=self.world.radii, solver=log, wall_time_s=wall_time_s,
        )
        res.metrics.update(compute_metrics(res))
        from .checks import run_warnings

        res.metrics["warnings"] = run_warnings(res)
        return res
