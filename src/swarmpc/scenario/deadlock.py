"""The ``[deadlock]`` table: yields and detours that resolve deadlocks (docs/safety.md, "Deadlock resolution")."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, model_validator

from .base import PosFloat, Strict


class DeadlockConfig(Strict):
    """An agent at its goal makes room for a neighbour stuck beside it; an agent still stuck
    short of its goal next to a neighbour tracks a detour instead of its goal.

    enabled: off by default (the goal campaigns and the ``swap8`` built-in turn it on).
    patience: s, how long a neighbour must have rested pressed on an agent at its goal before
        that agent yields (the first response to a deadlock: the neighbours make room).
    detour_patience: s, how long an agent must have made no progress before it counts as stuck
        and takes a detour (longer than ``patience``: the yields come first).
    progress: m, the least decrease of its way still to go over ``detour_patience`` that counts
        as progress. rest_speed: m/s, it counts as stuck only below this horizontal speed.
    tolerance: m, within this distance of its goal it never is stuck (the campaigns' 0.3 m).
    neighbour_range: m, and only with a neighbour (from the plans it received, or sensed) this
        close (centre to centre).
    clearance: m, the detour keeps the agents' centres this far apart at its corners (the far
        rows' pair distance, 2 (r_ag + eps(Hp)) = 0.745 m by default, and a margin).
    waypoint_reach: m, the agent moves on to the detour's next leg within this distance of a corner.
    lookahead: m, it tracks a hover at the point this far along the detour past its own
        projection on it (a carrot), the goal once that is nearer.
    max_extra: m, a detour longer than the straight line plus this is not taken (it would lead
        the agent far from its goal); the agent steps to its right instead.
    hold: s, the longest the agent tracks one detour before it checks its way again.
    yield_range: m, an agent at its goal makes room for a neighbour at rest this close (closer
        than goals are apart: the neighbour is stuck there) for ``patience`` seconds: it hovers
        ``yield_distance`` m from its goal, away from the neighbour, for ``yield_time`` s.
    """

    enabled: bool = False
    patience: PosFloat = 0.6
    detour_patience: PosFloat = 2.0
    progress: PosFloat = 0.15
    rest_speed: PosFloat = 0.15
    tolerance: PosFloat = 0.3
    neighbour_range: PosFloat = 1.2
    clearance: Annotated[float, Field(gt=0, le=5.0)] = 0.85
    waypoint_reach: PosFloat = 0.3
    lookahead: Annotated[float, Field(gt=0, le=5.0)] = 0.8
    max_extra: PosFloat = 3.0
    hold: PosFloat = 6.0
    yield_range: PosFloat = 0.8
    yield_distance: Annotated[float, Field(ge=0, le=5.0)] = 0.6
    yield_time: PosFloat = 3.0

    @model_validator(mode="after")
    def _consistent(self) -> "DeadlockConfig":
        if self.waypoint_reach >= self.clearance:
            raise ValueError(f"waypoint_reach ({self.waypoint_reach} m) must be below clearance "
                             f"({self.clearance} m)")
        if self.detour_patience < self.patience:
            raise ValueError(f"detour_patience ({self.detour_patience} s) must be at least patience "
                             f"({self.patience} s): the yields come first")
        return self
