"""The environment the agents fly in: obstacles (possibly moving), wind, and what sensors see.

The simulator owns the world; agents only get what their sensors report (obstacles and other
vehicles within the detection range d_thres), through :class:`~swarmpc.observation.Observation`.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .kernels.sensing import _within

from .dynamics.rigid_body import inertial_velocities
from .observation import Observation
from .coordination.sensing import NO_AGENTS, SensedAgents, SensedObstacle
from .dynamics.state import POS
from .dynamics.wind import WindField
from .scenario import Scenario

_NO_MASK = np.zeros((0, 0), dtype=bool)
_NO_MASK.setflags(write=False)


def _rows(agents, n: int) -> np.ndarray:
    """The sensors' indices: ``agents``, or all n (read-only, made once per n)."""
    return _all(n) if agents is None else np.asarray(agents, dtype=np.intp).reshape(-1)


@lru_cache(maxsize=8)
def _all(n: int) -> np.ndarray:
    return _read_only(np.arange(n))


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


class World:
    """Spherical obstacles moving at constant velocity, and the wind field (if any).

    Obstacle m is at centers0[m] + velocities[m] t (m); radii (M,) m.

    The sensors' reports hold read-only arrays (rows of arrays made for the step's reports, never
    the simulator's own), so agents may keep them but not change them.
    """

    def __init__(self, scenario: Scenario) -> None:
        obs = scenario.obstacles
        self.centers0 = np.array([o.center for o in obs], dtype=float).reshape(-1, 3)
        self.velocities = np.array([o.velocity for o in obs], dtype=float).reshape(-1, 3)
        self.radii = np.array([o.radius for o in obs], dtype=float)
        self._reported_velocities = _read_only(self.velocities.copy())  # what the reports share
        self.agent_radius = scenario.vehicle.radius
        n = len(scenario.agents)
        self.wind = WindField(scenario.wind, n, scenario.dt) if scenario.wind is not None else None
        self.dt = scenario.dt
        self.detection_range = scenario.avoidance.detection_range

    def centers(self, t) -> np.ndarray:
        """(M, 3) obstacle centres at time t, m; for times t (K,), (K, M, 3)."""
        return self.centers0 + np.multiply.outer(t, self.velocities)

    def sense_obstacles(
        self, position: np.ndarray, t: float, detection_range: float
    ) -> tuple[tuple[SensedObstacle, ...], np.ndarray]:
        """Obstacles whose centre is closer than d_thres (eq. 21's activation), and the mask (M,)."""
        sensed, masks = self.sense_all_obstacles(np.reshape(position, (1, 3)), t, detection_range)
        return sensed[0], masks[0] if self.radii.size else np.zeros(0, dtype=bool)

    def sense_all_obstacles(
        self, positions: np.ndarray, t: float, detection_range: float, agents=None
    ) -> tuple[list[tuple[SensedObstacle, ...]], np.ndarray]:
        """:meth:`sense_obstacles` for ``agents`` (default: every row of ``positions``): the sensed
        obstacles of each (one read-only report per obstacle and step, shared) and the masks (n, M)."""
        if not self.radii.size:
            return [()] * (positions.shape[0] if agents is None else len(agents)), _NO_MASK
        rows = _rows(agents, positions.shape[0])
        centers = _read_only(self.centers(t))
        velocities = self._reported_velocities
        ends, seen, mask = _within(np.ascontiguousarray(positions, dtype=float), rows, centers, float(detection_range),
                                   False)
        reports = [SensedObstacle(centers[m], float(self.radii[m]), velocities[m], m) for m in range(self.radii.size)]
        seen, out, a = seen.tolist(), [], 0
        for b in ends.tolist():
            out.append(tuple(reports[m] for m in seen[a:b]) if b > a else ())
            a = b
        return out, mask

    def sense_agents(
        self, agent: int, positions: np.ndarray, velocities: np.ndarray, detection_range: float
    ) -> SensedAgents:
        """Other vehicles closer than d_thres, as a range sensor would report them."""
        return self.sense_all_agents(positions, velocities, detection_range, [agent])[0]

    def sense_all_agents(
        self, positions: np.ndarray, velocities: np.ndarray, detection_range: float, agents=None
    ) -> list[SensedAgents]:
        """:meth:`sense_agents` for ``agents`` (default: every row of ``positions``), in one
        compiled pass over the pairs; the reports' rows are gathered once for all."""
        positions = np.ascontiguousarray(positions, dtype=float)
        ends, seen, _ = _within(positions, _rows(agents, positions.shape[0]), positions, float(detection_range), True)
        if not seen.size:
            return [NO_AGENTS] * ends.size
        r = self.agent_radius
        idx, pos, vel = _read_only(seen), _read_only(positions[seen]), _read_only(np.asarray(velocities)[seen])
        out, a = [], 0
        for b in ends.tolist():
            out.append(SensedAgents(idx[a:b], pos[a:b], vel[a:b], r) if b > a else NO_AGENTS)
            a = b
        return out

    def observe(self, step: int, t: float, states: np.ndarray, velocities: np.ndarray, detection_range: float,
                agents=None) -> tuple[list[Observation], np.ndarray]:
        """What the sensors of ``agents`` (default: all) report at step k, time t: each one's
        :class:`~swarmpc.control.agent.Observation` (its state (12,) and inertial velocity (3,), the
        obstacles and vehicles within d_thres) and the masks (n, M) of the obstacles each senses
        (row a for the a-th of ``agents``; (0, 0) without obstacles)."""
        positions = np.ascontiguousarray(states[:, POS], dtype=float)
        neighbours = self.sense_all_agents(positions, velocities, detection_range, agents)
        obstacles, masks = self.sense_all_obstacles(positions, t, detection_range, agents)
        own, vel = _read_only(np.array(states, dtype=float)), _read_only(np.array(velocities, dtype=float))
        ids = range(states.shape[0]) if agents is None else agents
        observations = [Observation(step, t, own[i], obstacles[a], neighbours[a], vel[i]) for a, i in enumerate(ids)]
        return observations, masks

    def observations(self, step: int, states: np.ndarray) -> tuple[list[Observation], np.ndarray]:
        """Every agent's :class:`~swarmpc.observation.Observation` at step k from the vehicles'
        states (N, 12) (NED, swarmpc's 12-state), as the simulator's sensors make them (the
        scenario's obstacles and d_thres), and the masks (N, M) of the obstacles each senses."""
        states = np.ascontiguousarray(states, dtype=float)
        return self.observe(step, step * self.dt, states, inertial_velocities(states), self.detection_range)

    def wind_at(self, step: int, positions: np.ndarray, velocities: np.ndarray) -> np.ndarray | None:
        """(N, 3) inertial wind at each agent for this control step, or None in still air."""
        return None if self.wind is None else self.wind.sample(step, positions, velocities)
