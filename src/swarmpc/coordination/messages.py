"""What agents tell each other."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..kernels.messages import _write_header


@dataclass(frozen=True, eq=False)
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
        packed: the plan with a header, as the compiled separating planes read stacked plans:
            row 0 (L, step, sender), row 1 (radius, 0, 0), rows 2..L+1 positions (read-only; made
            from the fields when not given).
        heard: {neighbour: step of the newest plan of it the sender held when it made this plan},
            the acknowledgement the plan window uses (:mod:`.window`; ``PlanHistory.heard``);
            None when not known (the peer did not say).
    """

    sender: int
    step: int
    time: float
    positions: np.ndarray
    velocity: np.ndarray
    radius: float
    packed: np.ndarray | None = field(default=None, repr=False)
    heard: dict[int, int] | None = field(default=None, repr=False)
    _at: dict = field(default_factory=dict, init=False, repr=False)  # positions_at's answers

    def __post_init__(self) -> None:
        if self.packed is None:
            object.__setattr__(self, "packed", _packed(self))

    @classmethod
    def in_buffer(cls, sender: int, step: int, time: float, buffer: np.ndarray, velocity: np.ndarray,
                  radius: float, heard: dict[int, int] | None = None) -> "PlanMessage":
        """The message whose positions are ``buffer[2:]`` (made with :func:`plan_buffer`): its header
        is written into rows 0-1 and the buffer becomes ``packed`` (read-only), without a copy."""
        _write_header(buffer, step, sender, radius)
        buffer.setflags(write=False)
        return cls(sender, step, time, buffer[2:], velocity, radius, buffer, heard)

    def positions_at(self, step: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """Predicted positions for steps ``step+1 .. step+horizon`` as (horizon, 3), and a mask
        (horizon,) of which of them the plan really covers. Steps past the plan's end are
        extrapolated with the plan's final velocity and acceleration: its input is held there
        (eqs. 10d, 18g), so under the prediction model the increments grow linearly.

        A message does not change once sent, and every receiver (and its sender, for its own
        planes) asks for the same (step, horizon): the answer is computed once per message and
        pair and returned read-only (copy it to modify it)."""
        key = (step, horizon)
        hit = self._at.get(key)
        if hit is None:
            hit = self._at[key] = self._positions_at(step, horizon)
        return hit

    def __reduce__(self):
        """Pickled (sent to a worker process) as its fields, without ``packed`` and the answers."""
        return PlanMessage, (self.sender, self.step, self.time, self.positions, self.velocity, self.radius, None,
                             self.heard)

    def _positions_at(self, step: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        last = self.positions.shape[0] - 1
        index, covered, extra, coef = _extrapolation(step - self.step, horizon, last)
        out = self.positions[index]
        if extra is not None:
            pos = self.positions
            step_v = pos[last] - pos[last - 1]
            step_a = step_v - (pos[last - 1] - pos[last - 2])
            out = out + extra * step_v + coef * step_a
        out.setflags(write=False)
        return out, covered


@lru_cache(maxsize=1024)
def _extrapolation(offset: int, horizon: int, last: int) -> tuple:
    """For plan rows offset+1 .. offset+horizon of a plan with rows 0..last: the rows to read,
    which are covered (read-only), and, when some are past the end and the plan has three
    points, the number of steps past the end e (horizon, 1) and e (e + 1) / 2 (else None)."""
    idx = offset + np.arange(1, horizon + 1)
    covered = idx <= last
    index = np.minimum(idx, last)
    extra = coef = None
    if not covered.all() and last >= 2:
        extra = np.maximum(idx - last, 0)[:, None].astype(float)
        coef = 0.5 * extra * (extra + 1.0)  # as (0.5 e)(e + 1) was evaluated inline
    for arr in (index, covered, extra, coef):
        if arr is not None:
            arr.setflags(write=False)
    return index, covered, extra, coef


def plan_buffer(rows: int) -> np.ndarray:
    """Room for a plan of ``rows`` positions (at ``[2:]``) and the header of :meth:`PlanMessage.in_buffer`."""
    return np.empty((rows + 2, 3))


def _packed(msg: PlanMessage) -> np.ndarray:
    """``msg.packed`` (see :class:`PlanMessage`): (L + 2, 3), read-only."""
    pos = msg.positions
    out = np.empty((pos.shape[0] + 2, 3))
    _write_header(out, msg.step, msg.sender, msg.radius)
    out[2:] = pos
    out.setflags(write=False)
    return out


class PairsUsed(dict):
    """{neighbour: step s of the newest plan pair whose planes an agent used}, and in ``window``
    {neighbour: bit mask of the pairs used, bit d for the pair of step s - d} (bit 0 always set;
    ``window.pairs_used``, recorded by ``result.PlanPairs``)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.window: dict[int, int] = {}
