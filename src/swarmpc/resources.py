"""What a run will cost, estimated from the scenario alone (before anything is allocated).

:func:`estimate` gives the steps, the bytes of the recording (the arrays a run keeps for all
K + 1 steps), the transient peak of the metrics computed at the end, and a rough wall time.
``swarmpc run`` refuses a run whose estimate exceeds :func:`memory_limit` (default: half of the
machine's memory) and ``swarmpc validate`` prints the estimate.

The byte counts follow the recording's layout (``simulation._Recording``, ``result.SolverLog``):
per agent and step, the 12 states, reference, thrust, virtual inputs and set-points (float64),
the plan (Hp + 1 rows of 3 float64; 3 rows with ``--no-plans``), one sensing flag per obstacle,
the solver records (44 bytes), and the plan pairs (2 bytes, and 6 per neighbour heard, at most N - 1;
none with ``--no-plans``). The metrics compare every pair of agents at every step (float64
temporaries of ~56 N^2 bytes per step). The controllers' plan windows
(``coordination.window.PlanWindow``) hold, per agent, ``WINDOW_SLOTS`` plans of every neighbour
heard and of its own (Hp + 3 rows of 3 float64 each), in rows made ``WINDOW_ROWS_STEP`` at a time
as neighbours appear.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from .scenario import Scenario

#: Plan rows kept with ``--no-plans``: rows 0..2, what the safety audit reads (P(2)).
SHORT_PLAN_ROWS = 3
#: Scenario files larger than this are refused before they are read.
MAX_SCENARIO_BYTES = 10 * 1024 * 1024

_PER_AGENT_STEP = 8 * (12 + 3 + 1 + 2 + 3) + 44  # states, reference, thrust, virtual, set-point; solver log
_PAIRWISE_PER_STEP = 56  # bytes per agent pair and step in the metrics' temporaries
#: plans a plan window keeps per sender, and how many senders' rows it makes at a time
#: (``coordination.window.DEPTH`` and ``ROWS_STEP``; not imported: this module imports no numba)
WINDOW_SLOTS, WINDOW_ROWS_STEP = 18, 8
# rough wall time per agent-step, s (DAQP, RK4 plant, 2-core Xeon): base + per neighbour heard
_STEP_BASE, _STEP_PER_NEIGHBOUR, _RK45_EXTRA, _SLSQP_FACTOR, _START = 90e-6, 2e-6, 70e-6, 12.0, 1.5


@dataclass(frozen=True)
class Estimate:
    """steps: control steps K. recording_bytes: arrays kept for the whole run.
    metrics_bytes: transient peak of the end-of-run metrics. wall_time_s: rough, this machine class.
    controller_bytes: the controllers' plan windows."""

    steps: int
    agents: int
    recording_bytes: int
    metrics_bytes: int
    wall_time_s: float
    controller_bytes: int = 0

    @property
    def peak_bytes(self) -> int:
        return self.recording_bytes + self.metrics_bytes + self.controller_bytes


def estimate(scenario: Scenario, *, plans: bool = True) -> Estimate:
    """The estimate for ``scenario`` (``plans=False``: recorded as with ``--no-plans``)."""
    n, m = len(scenario.agents), len(scenario.obstacles)
    records = scenario.steps + 1
    rows = scenario.planar_mpc.prediction_horizon + 1 if plans else SHORT_PLAN_ROWS
    neighbours = n - 1
    per_agent = _PER_AGENT_STEP + rows * 3 * 8 + m + (6 * neighbours + 2 if plans else 0)
    recording = records * n * per_agent + 1024
    metrics = records * n * n * _PAIRWISE_PER_STEP
    heard = neighbours
    comm = scenario.communication
    if comm is not None and comm.range < 1e6:
        heard = min(neighbours, 40)  # a limited range: a few dozen neighbours at most, typically
    step = WINDOW_ROWS_STEP  # rows as PlanWindow makes them (+ its own)
    window_rows = max(-(-heard // step) * step, min(max(neighbours, 1), step))
    plan_bytes = (scenario.planar_mpc.prediction_horizon + 3) * 3 * 8
    controllers = n * (window_rows + 1) * WINDOW_SLOTS * plan_bytes
    per_step = _STEP_BASE + _STEP_PER_NEIGHBOUR * heard
    if scenario.simulation.integrator.value == "rk45":
        per_step += _RK45_EXTRA
    if scenario.simulation.solver.value == "slsqp":
        per_step *= _SLSQP_FACTOR
    return Estimate(scenario.steps, n, int(recording), int(metrics), _START + records * n * per_step,
                    int(controllers))


def machine_memory() -> int | None:
    """Physical memory of this machine, bytes (None if unknown)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        return None


def memory_limit() -> int:
    """Bytes a run may need: half of the machine's memory (4 GB if unknown)."""
    total = machine_memory()
    return total // 2 if total else 4 * 1024**3


def human_bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB"):
        if abs(n) < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    return f"{n:.1f} TB"  # pragma: no cover


def human_seconds(s: float) -> str:
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"
