"""Agents as processes over Zenoh (``benchmarks/zenoh_lockstep.py``): what the network costs.

* **Lock-step overhead per swarm step**: the grid swarm (:func:`.scenarios.grid_scenario`, RK4
  plant) for N = 3, 10, 30, stepped in this process (median wall time of a step) and as a
  ``swarmpc world`` with N ``swarmpc agent`` processes on 127.0.0.1 (median time between the
  world's steps, from its record); the difference and the ratio, both from the same run.
* **Real-time deadline misses**: the same swarm with ``swarmpc world --realtime`` for N = 3, 10:
  the commands that missed their deadline, per agent and in all.

The world and agents run in fresh processes (Zenoh is never opened here); each is ended by pid.
On a machine with fewer cores than N + 1 processes the agents share them, and the figures show
that (the report records the cores and the load average).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ..scenario import parse_scenario, scenario_to_toml
from .scenarios import grid_scenario

_MAIN = "import sys; from swarmpc.cli import main; sys.exit(main(sys.argv[1:]))"


def _scenario(n: int, steps: int):
    data = grid_scenario(n, steps).model_dump(mode="json")
    data["simulation"]["integrator"] = "rk4"
    return parse_scenario(data, f"grid swarm N={n}")


def in_process_step_ms(scenario) -> float:
    """Median wall time of one swarm step in this process (ms), after one step to load the kernels."""
    from ..simulation import Simulation

    sim = Simulation(scenario)
    times = []
    try:
        while not sim.done:
            t0 = time.perf_counter()
            sim.step()
            times.append(time.perf_counter() - t0)
    finally:
        sim.fleet.close()
    return float(np.median(times[1:])) * 1e3


def networked(scenario, folder: Path, realtime: bool, timeout: float = 900.0) -> dict:
    """A ``swarmpc world`` and N ``swarmpc agent`` processes on a free 127.0.0.1 port; the world's
    network record (``metrics.json``)."""
    from ..net.cli import free_port

    path = folder / f"{scenario.name}.toml"
    path.write_text(scenario_to_toml(scenario), encoding="utf-8")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = folder / f"{'rt' if realtime else 'ls'}-{scenario.name}"
    cmd = [sys.executable, "-c", _MAIN]
    procs = [subprocess.Popen(cmd + ["world", str(path), "--listen", endpoint, "--out", str(out), "--no-plots",
                                     "--quiet", *(["--realtime"] if realtime else [])],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)]
    try:
        procs += [subprocess.Popen(cmd + ["agent", str(path), "--id", str(i), "--connect", endpoint, "--wait", "600"],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                  for i in range(len(scenario.agents))]
        _, err = procs[0].communicate(timeout=timeout)
        if procs[0].returncode != 0:
            raise RuntimeError(f"world failed: {err.decode(errors='replace').strip()}")
        return json.loads((out / "metrics.json").read_text())["network"]
    finally:
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def bench_network(lockstep_ns=(3, 10, 30), realtime_ns=(3, 10), steps: int = 250, log=print) -> dict:
    """The report (JSON-able): per N, lock-step step times and real-time misses."""
    report = {"cores": os.cpu_count(), "load_average_start": list(os.getloadavg()), "steps": steps,
              "lockstep": [], "realtime": []}
    with tempfile.TemporaryDirectory(prefix="swarmpc-net-bench-") as tmp:
        folder = Path(tmp)
        for n in lockstep_ns:
            sc = _scenario(n, steps)
            inproc = in_process_step_ms(sc)
            net = networked(sc, folder, realtime=False)
            zen = net["step_ms"]["median"]
            row = {"n": n, "in_process_step_ms": round(inproc, 3), "zenoh_step_ms": zen,
                   "overhead_ms": round(zen - inproc, 3), "ratio": round(zen / inproc, 2),
                   "zenoh_step_p99_ms": net["step_ms"]["p99"], "plan_delay_median_ms": net["plan_delay_ms"]["median"]}
            report["lockstep"].append(row)
            log(f"lock-step N={n}: in-process {inproc:.2f} ms/step, over Zenoh {zen:.2f} ms/step "
                f"(+{zen - inproc:.2f} ms, x{zen / inproc:.2f})")
        for n in realtime_ns:
            net = networked(_scenario(n, steps), folder, realtime=True)
            misses = net["deadline_misses"]
            row = {"n": n, "steps": steps + 1, "deadline_ms": round(net["deadline_s"] * 1e3, 3),
                   "misses_per_agent": misses, "misses_total": int(sum(misses)),
                   "miss_rate": round(sum(misses) / (n * (steps + 1)), 4), "world_late_steps": net["world_late_steps"],
                   "plan_delay_median_ms": net["plan_delay_ms"]["median"],
                   "plan_delay_p99_ms": net["plan_delay_ms"]["p99"],
                   "plans_lost": net["plans_lost"], "plans_expected": net["plans_expected"]}
            report["realtime"].append(row)
            log(f"real time N={n}: {row['misses_total']} of {n * (steps + 1)} commands missed the "
                f"{row['deadline_ms']:g} ms deadline ({100 * row['miss_rate']:.1f} %), per agent {misses}")
    report["load_average_end"] = list(os.getloadavg())
    return report


def format_network(report: dict) -> str:
    lines = [f"Agents as processes over Zenoh, 127.0.0.1, {report['cores']} cores, {report['steps']} steps "
             f"(load average {report['load_average_start'][0]:.1f} -> {report['load_average_end'][0]:.1f})",
             "lock-step (median swarm step):   N   in-process   over Zenoh   overhead   ratio"]
    for r in report["lockstep"]:
        lines.append(f"{'':32}{r['n']:>3}  {r['in_process_step_ms']:>8.2f} ms  {r['zenoh_step_ms']:>8.2f} ms"
                     f"  {r['overhead_ms']:>+7.2f} ms  x{r['ratio']:.2f}")
    lines.append("real time (deadline misses):     N   missed / commands   per agent")
    for r in report["realtime"]:
        lines.append(f"{'':32}{r['n']:>3}  {r['misses_total']:>6} / {r['n'] * r['steps']:<8}  "
                     f"({100 * r['miss_rate']:.1f} %)  {r['misses_per_agent']}")
    return "\n".join(lines)
