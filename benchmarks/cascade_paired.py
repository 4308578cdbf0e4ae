"""The compiled agent step (control/cascade.py) on and off, paired in one process.

    .venv/bin/python benchmarks/cascade_paired.py [--agents 3] [--steps 1000]

Two simulations of the same scenario are stepped alternately (which one goes first alternates
too), one with every agent's compiled step switched off, so the machine's drift falls on both
alike; prints each one's median and mean step, and checks that both recorded the same states
(the two paths are the same bit for bit). ``--agents 3`` is Case 1 (RK4 plant); more is the
bench's grid scenario with 3 m links (``swarmpc bench``'s scaling runs).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from swarmpc.bench import grid_scenario
from swarmpc.coordination.transport import LinkModelTransport
from swarmpc.scenario import load_scenario
from swarmpc.simulation import Simulation


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--agents", type=int, default=3)
    ap.add_argument("--steps", type=int, default=1000)
    args = ap.parse_args()
    if args.agents == 3:
        sc = load_scenario("case1")
        steps = min(args.steps, sc.steps + 1)

        def make() -> Simulation:
            return Simulation(sc, integrator="rk4")
    else:
        steps = args.steps
        sc = grid_scenario(args.agents, steps, comm_range=3.0)

        def make() -> Simulation:
            return Simulation(sc, integrator="rk4", transport=LinkModelTransport(args.agents, sc.communication))
    sims = {"compiled step": make(), "python path": make()}
    for agent in sims["python path"].agents:
        agent._cascade = None
    times: dict[str, list[float]] = {name: [] for name in sims}
    order = list(sims.items())
    for k in range(steps):
        for name, sim in (order if k % 2 else order[::-1]):
            t0 = time.perf_counter()
            sim.step()
            times[name].append(time.perf_counter() - t0)
    for name, values in times.items():
        v = np.array(values[1:]) * 1e3  # step 0 (cold) left out
        print(f"{name}: median {np.median(v):.3f} ms, mean {v.mean():.3f} ms per step ({v.size} steps)")
    a, b = (sim._rec.states[:steps] for sim in sims.values())
    print("same states:", bool(np.array_equal(a, b)))


if __name__ == "__main__":
    main()
