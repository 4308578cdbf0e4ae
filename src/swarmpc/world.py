"""The environment the agents fly in: obstacles (possibly moving), wind, and what sensors see.

The simulator owns the world; agents only get what their sensors report (obstacles and other
vehicles within the detection range d_thres), through :class:`~swarmpc.control.agent.Observation`.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .control.agent import Observation
from .coordination.sensing import NO_AGENTS, SensedAgents, SensedObstacle
from .coordination.constraints import row_norms
from .dynamics.state import POS
from .dynamics.wind import WindField
from .scenario import Scenario

#: agents up to which :meth:`World.sense_all_agents` computes one (N, N) distance matrix
_MATRIX_UP_TO = 400
_NO_MASK = np.zeros(0, dtype=bool)
_NO_MASK.setflags(write=False)


@lru_cache(maxsize=8)
def _others(n: int) -> np.ndarray:
    """(n, n) True off the diagonal (read-only): an agent does not sense itself."""
    out = ~np.eye(n, dtype=bool)
    out.setflags(write=False)
    return out


class World:
    """Spherical obstacles moving at constant velocity, and the wind field (if any).

    Obstacle m is at centers0[m] + velocities[m] t (m); radii (M,) m.
    """

    def __init__(self, scenario: Scenario) -> None:
        obs = scenario.obstacles
        self.centers0 = np.array([o.center for o in obs], dtype=float).reshape(-1, 3)
        self.velocities = np.array([o.velocity for o in obs], dtype=float).reshape(-1, 3)
        self.radii = np.array([o.radius for o in obs], dtype=float)
        self.agent_radius = scenario.vehicle.radius
        n = len(scenario.agents)
        self.wind = WindField(scenario.wind, n, scenario.dt) if scenario.wind is not None else None

    def centers(self, t: float) -> np.ndarray:
        """(M, 3) obstacle centres at time t, m."""
        return self.centers0 + t * self.velocities

    def sense_obstacles(
        self, position: np.ndarray, t: float, detection_range: float
    ) -> tuple[tuple[SensedObstacle, ...], np.ndarray]:
        """Obstacles whose centre is closer than d_thres (eq. 21's activation), and the mask (M,)."""
        if not self.radii.size:
            return (), _NO_MASK
        centers = self.centers(t)
        mask = row_norms(centers - position)[:, 0] < detection_range
        sensed = tuple(
            SensedObstacle(centers[m].copy(), float(self.radii[m]), self.velocities[m].copy())
            for m in np.flatnonzero(mask)
        )
        return sensed, mask

    def sense_agents(
        self, agent: int, positions: np.ndarray, velocities: np.ndarray, detection_range: float
    ) -> SensedAgents:
        """Other vehicles closer than d_thres, as a range sensor would report them."""
        near = np.flatnonzero(row_norms(positions - positions[agent])[:, 0] < detection_range)
        near = near[near != agent]
        return SensedAgents(near, positions[near], velocities[near], self.agent_radius)  # copies: rows of its own

    def sense_all_agents(
        self, positions: np.ndarray, velocities: np.ndarray, detection_range: float
    ) -> list[SensedAgents]:
        """:meth:`sense_agents` for every agent (index i of the list), the distances of up to
        ``_MATRIX_UP_TO`` agents as one matrix."""
        n = positions.shape[0]
        if n > _MATRIX_UP_TO:
            return [self.sense_agents(i, positions, velocities, detection_range) for i in range(n)]
        r = self.agent_radius
        if n < 8:  # few agents: per row (cheaper than gathering and splitting)
            diff = positions[None, :, :] - positions[:, None, :]  # [i, j] = p_j - p_i
            near = (np.sqrt(np.add.reduce(diff * diff, axis=2)) < detection_range) & _others(n)
            out = []
            for row in near:
                idx = np.nonzero(row)[0]
                out.append(SensedAgents(idx, positions[idx], velocities[idx], r) if idx.size else NO_AGENTS)
            return out
        # per coordinate (the same sums, ((dx^2 + dy^2) + dz^2), without the strided reduction)
        x, y, z = positions[:, 0], positions[:, 1], positions[:, 2]
        dx, dy, dz = x[None, :] - x[:, None], y[None, :] - y[:, None], z[None, :] - z[:, None]
        near = (np.sqrt(dx * dx + dy * dy + dz * dz) < detection_range) & _others(n)
        sensor, seen = np.nonzero(near)  # row-major: sensor ascending, seen ascending per sensor
        ends = np.cumsum(np.count_nonzero(near, axis=1)).tolist()
        pos, vel = positions[seen], velocities[seen]  # gathered once for all agents
        out, a = [], 0
        for b in ends:  # each agent gets copies of its own rows
            out.append(SensedAgents(seen[a:b].copy(), pos[a:b].copy(), vel[a:b].copy(), r) if b > a else NO_AGENTS)
            a = b
        return out

    def observe(self, step: int, t: float, states: np.ndarray, velocities: np.ndarray, detection_range: float,
                agents=None) -> tuple[list[Observation], list[np.ndarray]]:
        """What the sensors of ``agents`` (default: all) report at step k, time t: each one's
        :class:`~swarmpc.control.agent.Observation` (its state (12,) and inertial velocity (3,), the
        obstacles and vehicles within d_thres) and the mask (M,) of the obstacles it senses."""
        positions = states[:, POS]
        neighbours = self.sense_all_agents(positions, velocities, detection_range)
        observations, masks = [], []
        for i in range(states.shape[0]) if agents is None else agents:
            sensed, mask = self.sense_obstacles(positions[i], t, detection_range)
            observations.append(Observation(step, t, states[i].copy(), sensed, neighbours[i], velocities[i]))
            masks.append(mask)
        return observations, masks

    def wind_at(self, step: int, positions: np.ndarray, velocities: np.ndarray) -> np.ndarray | None:
        """(N, 3) inertial wind at each agent for this control step, or None in still air."""
        return None if self.wind is None else self.wind.sample(step, positions, velocities)
