"""DAQP's warm start in a large swarm: how many x-y solves start from the previous active set by
row key, the iterations per QP and DAQP's own C time per step; and the tracemalloc peak.

    .venv/bin/python benchmarks/warm_keys.py [N] [STEPS]      (default 100 agents, 100 steps)

The bench's grid scenario (3 m links, RK4), the agents' steps through the MPCs' own updates (the
one-call agent step, control/cascade.py, runs the same x-y step inside one call). Rows are keyed by (kind, source, step) when every
half-space says what it is about (``HalfSpaces.source``), else by index; with index keys a
change in the neighbours in range changes the key of every later row.
"""

from __future__ import annotations

import sys
import time
import tracemalloc

import numpy as np

import swarmpc.kernels.mpc_step as compiled_mpc
from swarmpc.kernels import daqp_c
from swarmpc.bench import grid_scenario
from swarmpc.coordination.transport import LinkModelTransport
from swarmpc.simulation import Simulation


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 100
    steps = int(sys.argv[2]) if len(sys.argv) > 2 else 100
    sc = grid_scenario(n, steps, comm_range=3.0)
    sim = Simulation(sc, integrator="rk4", transport=LinkModelTransport(n, sc.communication))
    for agent in sim.agents:  # each x-y step through planar_step from Python (the one-call step runs it inside)
        agent._cascade = None
    real = compiled_mpc.planar_step
    calls = []

    def counted(args, gain, z_plan, ws, *rest):
        info = daqp_c.slot_arrays(*ws[daqp_c.WS_SLOT:])[3]  # the warm slot's [has a solve, m, n_keys, keys held]
        before = info.copy()
        out = real(args, gain, z_plan, ws, *rest)
        calls.append((sim.k, before[0] == 1 and before[2] == info[2], out[1], out[2]))
        return out

    compiled_mpc.planar_step = counted
    try:
        wall = []
        for _ in range(steps + 1):
            t0 = time.perf_counter()
            sim.step()
            wall.append(time.perf_counter() - t0)
    finally:
        compiled_mpc.planar_step = real
    rec = np.array([c for c in calls if c[0] > 0], dtype=float)
    print(f"N={n}, {steps} steps: x-y solves warm by key {rec[:, 1].mean():.1%}; iterations per QP "
          f"median {np.median(rec[:, 2]):.0f}, mean {rec[:, 2].mean():.1f}, p90 {np.percentile(rec[:, 2], 90):.0f}; "
          f"DAQP C time {rec[:, 3].sum() / steps * 1e3:.2f} ms per step; median step {np.median(wall[1:]) * 1e3:.1f} ms")
    tracemalloc.start()
    traced = Simulation(sc, integrator="rk4", transport=LinkModelTransport(n, sc.communication))
    for _ in range(20):
        traced.step()
    print(f"tracemalloc peak over construction + 20 steps: {tracemalloc.get_traced_memory()[1] / 1e6:.1f} MB")
    tracemalloc.stop()


if __name__ == "__main__":
    main()
