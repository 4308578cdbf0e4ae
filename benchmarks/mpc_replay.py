"""Time each MPC's update on its own: agent 0's altitude and x-y updates over the first STEPS
steps of Case 1 (RK4; agent 0 without the one-call agent step, control/cascade.py) are recorded, then replayed on fresh MPCs, with the compiled step (one call:
build, DAQP, plan; the default) and with the generic path (build a QuadraticProgram, the solver's
``solve``, the plan). Medians per call, five replays each, alternated.

    .venv/bin/python benchmarks/mpc_replay.py [STEPS]      (default 800)
"""

from __future__ import annotations

import copy
import sys
import time

import numpy as np

from swarmpc.control.altitude import AltitudeMPC
from swarmpc.control.planar import PlanarMPC
from swarmpc.scenario import load_scenario
from swarmpc.simulation import Simulation


class _Generic:
    """The same solver, seen through a wrapper: the MPCs then take their generic path."""

    def __init__(self, inner) -> None:
        self.inner, self.name = inner, inner.name

    def solve(self, qp, x0=None):
        return self.inner.solve(qp, x0)


def record(steps: int) -> dict[str, list]:
    calls: dict[str, list] = {"altitude": [], "planar": []}
    sim = Simulation(load_scenario("case1"), integrator="rk4")
    agent = sim.agents[0]
    agent._cascade = None  # its step through the MPCs' own updates (the one-call agent step bypasses them)
    for name, mpc in (("altitude", agent.altitude), ("planar", agent.planar)):
        real = mpc.update

        def recording(*args, real=real, name=name, **kwargs):
            calls[name].append(copy.deepcopy((args, kwargs)))
            return real(*args, **kwargs)

        mpc.update = recording
    for _ in range(steps):
        sim.step()
    return calls


def replay(calls: list, mpc) -> float:
    times = []
    for args, kwargs in calls:
        t0 = time.perf_counter()
        mpc.update(*args, **kwargs)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    steps = int(sys.argv[1]) if len(sys.argv) > 1 else 800
    calls = record(steps)
    sc = load_scenario("case1")
    for name in ("altitude", "planar"):
        out: dict[str, list[float]] = {"compiled": [], "generic": []}
        for _ in range(5):
            for path in out:
                mpc = getattr(Simulation(sc, integrator="rk4").agents[0], name)
                assert isinstance(mpc, (AltitudeMPC, PlanarMPC)) and mpc._compiled is not None
                if path == "generic":
                    mpc.solver = _Generic(mpc.solver)
                out[path].append(replay(calls[name], mpc))
        print(f"{name}: median per call, compiled step {np.median(out['compiled']) * 1e6:.1f} µs, "
              f"generic path {np.median(out['generic']) * 1e6:.1f} µs ({len(calls[name])} calls)")


if __name__ == "__main__":
    main()
