"""The configuration and the run of every part, one after the other."""

from __future__ import annotations

import os
import resource
import sys
from dataclasses import dataclass
from typing import Callable

from ..scenario import load_scenario, parse_scenario
from .case1 import bench_case1, bench_controller, timed_run
from .kernels import bench_plant, bench_scaling
from .probe import perf
from .report import cpu_probe, machine_info
from .scenarios import truncated
from .startup import bench_startup


@dataclass(frozen=True)
class BenchConfig:
    quick: bool = False
    repeats: int = 3
    case1_steps: int | None = None  #: None: the whole run
    paper_steps: int | None = None  #: the paper's method as published: None, the whole run
    controller_steps: int | None = None
    plant_ns: tuple[int, ...] = (3, 100)
    plant_repeats: int = 200
    scaling_ns: tuple[int, ...] = (3, 10, 30, 100)
    scaling_steps: int = 100
    trace_steps: int = 10
    comm_range: float = 3.0
    startup_repeats: int = 3
    startup_steps: int | None = None  #: None: the whole Case 1

    @classmethod
    def quick_config(cls) -> "BenchConfig":
        return cls(quick=True, repeats=1, case1_steps=40, paper_steps=4, controller_steps=30, plant_ns=(3,),
                   plant_repeats=20, scaling_ns=(3, 10), scaling_steps=12, trace_steps=3,
                   startup_repeats=1, startup_steps=40)


def warm_up() -> float:
    """Compile (or load from the kernels' cache) the kernels and import everything; seconds taken.
    Case 1 (the compiled agent step, control/cascade.py, compiled once for every case it meets),
    and Case 2's start with the obstacle moved into range in both formulations."""
    t0 = perf()
    sc = truncated(load_scenario("case1"), 3)
    for integ in ("rk45", "rk4"):
        timed_run(sc, integrator=integ)
    data = truncated(load_scenario("case2"), 3).model_dump(mode="json")
    data["obstacles"] = [{"center": [0.5, 0.5, -0.5], "radius": 0.2}]
    for formulation in ("safe", "paper"):
        data["avoidance"]["formulation"] = formulation
        timed_run(parse_scenario(data), integrator="rk4")
    return perf() - t0


def run_bench(config: BenchConfig | None = None, log: Callable[[str], None] | None = None) -> dict:
    """Run every part and return the report (a JSON-able dict)."""
    cfg = config or BenchConfig()
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    t_start = perf()
    report: dict = {"machine": machine_info(), "quick": cfg.quick}
    report["warm_up_s"] = warm_up()
    log(f"warm-up (imports, numba kernels): {report['warm_up_s']:.2f} s")
    report["case1"] = bench_case1(cfg.repeats, cfg.case1_steps, cfg.paper_steps, log)
    report["controller"] = bench_controller(cfg.controller_steps, log)
    report["plant"] = bench_plant(cfg.plant_ns, cfg.plant_repeats)
    report["scaling"] = bench_scaling(cfg.scaling_ns, cfg.scaling_steps, cfg.comm_range, cfg.trace_steps, log)
    log("process start-up (fresh interpreters) ...")
    report["startup"] = bench_startup(cfg.startup_repeats, cfg.startup_steps)
    report["machine"]["load_average_at_end"] = list(os.getloadavg())
    report["machine"]["cpu_probe_s_at_end"] = cpu_probe()
    report["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    report["bench_wall_s"] = perf() - t_start
    return report
