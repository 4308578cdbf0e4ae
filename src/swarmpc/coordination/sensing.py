"""What an agent's sensors report: other vehicles (stacked) and obstacles within the detection range.

The simulator's :class:`~swarmpc.world.World` fills them in; the avoidance rows
(:mod:`.avoidance`) use them for neighbours without a usable plan and for obstacles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SensedAgent:
    """Another vehicle as a range sensor reports it: index, position (3,) m, velocity (3,) m/s,
    radius r_ag m. Used when no usable plan from it has arrived (loss, delay, failure)."""

    agent: int
    position: np.ndarray
    velocity: np.ndarray
    radius: float


@dataclass(frozen=True)
class SensedAgents:
    """The other vehicles a range sensor reports, stacked: indices agents (n,), positions (n, 3) m,
    velocities (n, 3) m/s (arrays of its own), common radius r_ag m. Iterating gives one
    :class:`SensedAgent` each; the safe formulation only needs those without a usable plan."""

    agents: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    radius: float

    def __len__(self) -> int:
        return self.agents.shape[0]

    def __iter__(self):
        pos, vel, r = self.positions, self.velocities, self.radius
        return (SensedAgent(j, pos[n], vel[n], r) for n, j in enumerate(self.agents.tolist()))

    def without(self, known) -> "SensedAgents":
        """Those whose index is not in ``known`` (a dict or set of agent indices)."""
        if not self.agents.shape[0]:
            return self
        agents = self.agents.tolist()
        if (known.keys() if isinstance(known, dict) else known) >= set(agents):  # the usual case (see below)
            return NO_AGENTS
        keep = [j not in known for j in agents]
        if not any(keep):  # the usual case in the safe formulation: every neighbour has a plan
            return NO_AGENTS
        if all(keep):
            return self
        idx = np.nonzero(keep)[0]
        return SensedAgents(self.agents[idx], self.positions[idx], self.velocities[idx], self.radius)


NO_AGENTS = SensedAgents(np.zeros(0, dtype=np.intp), np.zeros((0, 3)), np.zeros((0, 3)), 0.0)
for _empty in (NO_AGENTS.agents, NO_AGENTS.positions, NO_AGENTS.velocities):
    _empty.setflags(write=False)  # shared: read-only, as a sensor's report is


@dataclass(frozen=True)
class SensedObstacle:
    """An obstacle as an agent's sensor reports it: centre (3,) m, radius r_obs m, velocity (3,) m/s,
    and the index it is tracked by (-1: untracked)."""

    center: np.ndarray
    radius: float
    velocity: np.ndarray
    index: int = -1
