"""One line of JSON with the speed figures used in docs/performance.md, for the swarmpc on sys.path.

    .venv/bin/python benchmarks/figures.py [--warm] [--skip-case1] [--steps 800] [--n100-steps 30]

case1_rk4_s / case1_rk45_s: Case 1 end to end (construct + every step + metrics), one run each;
split: the bench's controller split (µs per agent-step, medians) on the first --steps of Case 1
(RK4 plant); n100_step_ms: median swarm step of the bench's grid scenario with 100 agents (3 m
links, RK4). --warm switches on DAQP's warm start (control/qp.py, DAQP_WARM_START).
Compare two source trees by running it alternately with each on PYTHONPATH (benchmarks/ab.sh).
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

import swarmpc
import swarmpc.control.qp as qp_module
from swarmpc.bench import controller_split, grid_scenario, profile_run, timed_run, truncated
from swarmpc.coordination.transport import LinkModelTransport
from swarmpc.scenario import load_scenario
from swarmpc.simulation import Simulation


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--warm", action="store_true")
    ap.add_argument("--skip-case1", action="store_true")
    ap.add_argument("--steps", type=int, default=800)
    ap.add_argument("--n100-steps", type=int, default=30)
    args = ap.parse_args()
    if args.warm:
        qp_module.DAQP_WARM_START = True
    out = {"src": swarmpc.__file__, "load_start": os.getloadavg()[0]}
    sc = load_scenario("case1")
    for integ in ("rk4", "rk45"):  # warm-up: imports, numba caches
        timed_run(truncated(sc, 3), integrator=integ)
    if not args.skip_case1:
        out["case1_rk4_s"] = timed_run(sc, integrator="rk4").wall_s
        out["case1_rk45_s"] = timed_run(sc, integrator="rk45").wall_s
    s = controller_split(profile_run(Simulation(sc, integrator="rk4"), args.steps))
    out["split"] = {k: round(s[k]["median"], 1) for k in ("controller_total", "qp_assembly", "solve", "messaging")}
    out["split"].update({k: round(v["median"], 1) for k, v in s["of_which"].items()})
    g = grid_scenario(100, args.n100_steps, comm_range=3.0)
    sim = Simulation(g, integrator="rk4", transport=LinkModelTransport(100, g.communication))
    times = []
    for _ in range(args.n100_steps + 1):
        t0 = time.perf_counter()
        sim.step()
        times.append(time.perf_counter() - t0)
    out["n100_step_ms"] = round(float(np.median(times[1:]) * 1e3), 1)
    out["load_end"] = os.getloadavg()[0]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
