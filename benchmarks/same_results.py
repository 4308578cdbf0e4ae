"""Bit-for-bit check of what a run records, between two versions of the code.

    .venv/bin/python benchmarks/same_results.py save runs/ref.pkl       # with the old code on sys.path
    .venv/bin/python benchmarks/same_results.py compare runs/ref.pkl    # with the new code

Runs Case 1 (RK4), Case 2 (RK45), lossy_comms (RK4) and the bench's 30-agent grid (60 steps,
3 m links) to the end and compares every recorded state, plan, thrust and virtual input exactly.
"""

from __future__ import annotations

import pickle
import sys

import numpy as np

from swarmpc.bench import grid_scenario
from swarmpc.scenario import load_scenario
from swarmpc.simulation import Simulation

CASES = (("case1", "rk4"), ("case2", "rk45"), ("lossy_comms", "rk4"), ("grid30", "rk4"))
KEYS = ("states", "plans", "thrust", "virtual")


def record() -> dict:
    runs = {}
    for name, integ in CASES:
        sc = grid_scenario(30, 60, comm_range=3.0) if name == "grid30" else load_scenario(name)
        sim = Simulation(sc, integrator=integ)
        while not sim.done:
            sim.step()
        res = sim.result()
        runs[name] = {key: getattr(res, key) for key in KEYS}
        runs[name]["mse"] = res.metrics["mse"]
    return runs


def main(mode: str, path: str) -> int:
    runs = record()
    if mode == "save":
        with open(path, "wb") as fh:
            pickle.dump(runs, fh)
        return 0
    with open(path, "rb") as fh:
        ref = pickle.load(fh)
    same = True
    for name, run in runs.items():
        for key in KEYS:
            if not np.array_equal(run[key], ref[name][key]):
                same = False
                print(f"{name} {key}: differs, max abs {np.max(np.abs(run[key] - ref[name][key])):.3e}")
        print(f"{name}: MSE {run['mse']} (reference {ref[name]['mse']})")
    print("bit-identical" if same else "NOT bit-identical")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2]))
