"""Building each agent's avoidance constraints from what it knows: its own state and plan, the
plans it received, and the obstacles it senses.

``paper``: eq. (20) keep-out spheres of radius 2 r_ag around the neighbours' step k-1 predictions,
for h = 1..Hp-1 (the steps their plans cover), and eq. (21) spheres of radius r_ag + r_obs around
each sensed obstacle for h = 1..Hp. The planar MPC linearises them around its previous plan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .constraints import KeepOuts, Kind
from .messages import PlanMessage


@dataclass(frozen=True)
class SensedObstacle:
    """An obstacle as an agent's sensor reports it: centre (3,) m, radius r_obs m, velocity (3,) m/s."""

    center: np.ndarray
    radius: float
    velocity: np.ndarray


def neighbour_keepouts(
    step: int, inbox: dict[int, PlanMessage], horizon: int, radius: float, margin: float
) -> KeepOuts:
    """Eq. (20): rows for every neighbour plan, for the horizon steps the plan covers."""
    parts = []
    for msg in inbox.values():
        centers, covered = msg.positions_at(step, horizon)
        steps = np.arange(1, horizon + 1)[covered]
        if not steps.size:
            continue
        parts.append(
            KeepOuts(
                steps,
                centers[covered],
                np.full(steps.size, radius + msg.radius + margin),
                np.full(steps.size, Kind.AGENT, dtype=int),
            )
        )
    return KeepOuts.concat(parts)


def obstacle_keepouts(
    sensed: tuple[SensedObstacle, ...], horizon: int, ts: float, radius: float, margin: float
) -> KeepOuts:
    """Eq. (21): rows for every sensed obstacle at h = 1..Hp (moving ones predicted at constant velocity)."""
    parts = []
    steps = np.arange(1, horizon + 1)
    for obs in sensed:
        centers = obs.center + np.outer(steps * ts, obs.velocity)
        parts.append(
            KeepOuts(
                steps, centers, np.full(horizon, obs.radius + radius + margin),
                np.full(horizon, Kind.OBSTACLE, dtype=int),
            )
        )
    return KeepOuts.concat(parts)
