"""Range sensing over all pairs in one compiled pass (:class:`swarmpc.world.World`)."""

from __future__ import annotations

import numpy as np
from . import jit


@jit
def _within(points, rows, targets, detection_range, skip_self):
    """For each sensor points[rows[a]]: the targets closer than ``detection_range`` (strict <), by
    the distance sqrt((dx^2 + dy^2) + dz^2) of d = target - point (the sum np.add.reduce makes of
    a row of three), skipping target rows[a] itself if ``skip_self``. Returns ends (n,) (sensor
    a's targets are seen[ends[a-1]:ends[a]], ascending), seen and the mask (n, M)."""
    n, m = rows.shape[0], targets.shape[0]
    ends = np.empty(n, dtype=np.intp)
    seen = np.empty(n * m, dtype=np.intp)
    mask = np.zeros((n, m), dtype=np.bool_)
    c = 0
    for a in range(n):
        i = rows[a]
        px, py, pz = points[i, 0], points[i, 1], points[i, 2]
        for j in range(m):
            if skip_self and j == i:
                continue
            dx, dy, dz = targets[j, 0] - px, targets[j, 1] - py, targets[j, 2] - pz
            if np.sqrt(dx * dx + dy * dy + dz * dz) < detection_range:
                seen[c] = j
                mask[a, j] = True
                c += 1
        ends[a] = c
    return ends, seen[:c], mask

