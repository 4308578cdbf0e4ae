"""The benchmark's scenarios: the generated grid swarm, and any scenario cut short."""

from __future__ import annotations

import math

from ..scenario import Scenario, parse_scenario


def grid_scenario(n: int, steps: int, *, spacing: float = 1.0, dt: float = 0.02,
                  comm_range: float | None = None) -> Scenario:
    """N agents on a square grid ``spacing`` m apart on the ground (z = 0), ceil(sqrt N) per row,
    centred on the origin, all following one line reference that starts 2 m above the grid centre
    and moves at (1.0, 0.5, -0.1) m/s (NED: climbing); links limited to ``comm_range`` m
    (``[communication] range``) if given. Default controller settings otherwise."""
    cols = math.ceil(math.sqrt(n))
    starts = []
    for idx in range(n):
        row, col = divmod(idx, cols)
        starts.append([(col - (cols - 1) / 2) * spacing, (row - (math.ceil(n / cols) - 1) / 2) * spacing, 0.0])
    data = {
        "name": f"grid{n}",
        "description": f"{n} agents on a {spacing:g} m grid following a line",
        "duration": round(steps * dt, 10),
        "dt": dt,
        "reference": {"type": "line", "start": [0.0, 0.0, -2.0], "velocity": [1.0, 0.5, -0.1]},
        "agents": [{"start": s} for s in starts],
    }
    if comm_range is not None:
        data["communication"] = {"range": comm_range}
    return parse_scenario(data, f"grid scenario N={n}")


def truncated(scenario: Scenario, steps: int) -> Scenario:
    """The same scenario stopped after ``steps`` control steps (the first steps are unchanged)."""
    data = scenario.model_dump(mode="json")
    data["duration"] = round(steps * scenario.dt, 10)
    return parse_scenario(data, f"{scenario.name} (first {steps} steps)")
