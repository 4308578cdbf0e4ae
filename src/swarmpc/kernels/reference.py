"""A spiral reference tabulated on the control-step grid, compiled (:mod:`swarmpc.reference`)."""

from __future__ import annotations

import numpy as np
from . import jit


@jit
def _spiral_grid(t0s, dt, n, cx, cy, radius, z0, climb, omega, phase):
    """A spiral's positions and velocities (B, n, 3) at t0s[b] + dt j, j = 0..n-1, as ``_position`` /
    ``_velocity`` evaluate them (scalar libm cos/sin instead of NumPy's array loops: an ulp or so)."""
    pos, vel = np.empty((t0s.shape[0], n, 3)), np.empty((t0s.shape[0], n, 3))
    for b in range(t0s.shape[0]):
        t0 = t0s[b]
        for j in range(n):
            t = t0 + dt * float(j)
            ang = omega * t + phase
            cos, sin = np.cos(ang), np.sin(ang)
            pos[b, j, 0], pos[b, j, 1], pos[b, j, 2] = cx + radius * cos, cy + radius * sin, z0 + climb * t
            vel[b, j, 0], vel[b, j, 1], vel[b, j, 2] = -radius * omega * sin, radius * omega * cos, climb
    return pos, vel

