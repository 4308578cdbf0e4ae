"""A plan message's packed header (:class:`swarmpc.coordination.messages.PlanMessage`)."""

from __future__ import annotations

from . import jit


@jit
def _write_header(buffer, step, sender, radius):
    """``packed``'s header rows: (L, step, sender), (radius, 0, 0) (one compiled call, not six item writes)."""
    buffer[0, 0], buffer[0, 1], buffer[0, 2] = buffer.shape[0] - 2, step, sender
    buffer[1, 0], buffer[1, 1], buffer[1, 2] = radius, 0.0, 0.0

