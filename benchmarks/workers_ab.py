"""One process against worker processes on the bench's 100-agent grid, alternating.

    .venv/bin/python benchmarks/workers_ab.py            # N = 100, 100 steps, 1 and 2 workers, twice
    .venv/bin/python benchmarks/workers_ab.py 30 2 3     # N = 30, 1/2/3 workers... (N, then worker counts)

Prints the median and p99 swarm step (steps 1..99, RK4 plant, links limited to 3 m) per run.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from swarmpc import Simulation
from swarmpc.bench import grid_scenario
from swarmpc.coordination.transport import LinkModelTransport


def main(argv: list[str]) -> int:
    n = int(argv[0]) if argv else 100
    counts = [int(a) for a in argv[1:]] or [1, 2]
    sc = grid_scenario(n, 99, comm_range=3.0)
    for _ in range(2):
        for workers in counts:
            sim = Simulation(sc, integrator="rk4", transport=LinkModelTransport(n, sc.communication), workers=workers)
            times = []
            for _ in range(sc.steps + 1):
                t0 = time.perf_counter()
                sim.step()
                times.append(time.perf_counter() - t0)
            sim.fleet.close()
            ms = np.array(times[1:]) * 1e3
            print(f"N={n} workers={workers}: median {np.median(ms):.2f} ms, p99 {np.percentile(ms, 99):.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
