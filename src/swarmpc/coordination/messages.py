"""What agents tell each other."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PlanMessage:
    """An agent's predicted trajectory, broadcast once per control step.

    Attributes:
        sender: agent index (0-based).
        step: control step k at which the plan was made.
        time: t_k, s.
        positions: (Hp+1, 3) inertial positions, m: row 0 is the measured position at t_k,
            row h the prediction for t_{k+h}.
        velocity: (3,) measured inertial velocity at t_k, m/s.
        radius: sender's safe radius r_ag, m.
    """

    sender: int
    step: int
    time: float
    positions: np.ndarray
    velocity: np.ndarray
    radius: float

    def positions_at(self, step: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """Predicted positions for steps ``step+1 .. step+horizon`` as (horizon, 3), and a mask
        (horizon,) of which of them the plan really covers. Steps past the plan's end are
        extrapolated with the plan's final velocity and acceleration: its input is held there
        (eqs. 10d, 18g), so under the prediction model the increments grow linearly.

        A message does not change once sent, and every receiver (and its sender, for its own
        planes) asks for the same (step, horizon): the answer is computed once per message and
        pair and returned read-only (copy it to modify it)."""
        cache = self.__dict__.get("_at")
        if cache is None:
            cache = self.__dict__["_at"] = {}
        key = (step, horizon)
        hit = cache.get(key)
        if hit is None:
            hit = cache[key] = self._positions_at(step, horizon)
        return hit

    def _positions_at(self, step: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        offset = step - self.step
        idx = offset + np.arange(1, horizon + 1)
        last = self.positions.shape[0] - 1
        covered = idx <= last
        out = self.positions[np.minimum(idx, last)]
        if not covered.all() and last >= 2:
            pos = self.positions
            step_v = pos[last] - pos[last - 1]
            step_a = step_v - (pos[last - 1] - pos[last - 2])
            extra = np.maximum(idx - last, 0)[:, None].astype(float)
            out = out + extra * step_v + 0.5 * extra * (extra + 1.0) * step_a
        out.setflags(write=False)
        covered.setflags(write=False)
        return out, covered
