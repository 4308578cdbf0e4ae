"""The machine the benchmark ran on, and the plain-text summary of a report."""

from __future__ import annotations

import os
import platform
import sys
import time

import numpy as np

from .probe import CONTROLLER_PARTS
from .startup import format_startup


def machine_info() -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import daqp  # noqa: F401
    import scipy

    from importlib.metadata import version

    return {
        "cpu": cpu, "cores": os.cpu_count(), "python": sys.version.split()[0], "platform": platform.platform(),
        "numpy": np.__version__, "scipy": scipy.__version__, "numba": version("numba"), "daqp": version("daqp"),
        "load_average_at_start": list(os.getloadavg()),
        "cpu_probe_s_at_start": cpu_probe(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def cpu_probe() -> float:
    """Seconds for a fixed pure-Python loop (3e6 integer additions, best of 3): how fast this
    machine runs Python right now. On a shared virtual machine it moves between runs (0.08-0.14 s
    on the project's), and the bench's figures move with it; the load average does not show it."""
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        x = 0
        for i in range(3_000_000):
            x += i
        best = min(best, time.perf_counter() - t0)
    return best


def format_report(rep: dict) -> str:
    """A plain-text summary of :func:`run_bench`'s report."""
    m, c1, ctl = rep["machine"], rep["case1"], rep["controller"]
    lines = [f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numba {m['numba']}, "
             f"load average {m['load_average_at_start'][0]:.2f} at start, CPU probe "
             f"{m['cpu_probe_s_at_start']:.3f} s at start, {m.get('cpu_probe_s_at_end', float('nan')):.3f} s at end "
             "(a fixed pure-Python loop: lower is faster)"]
    ext = f" (first {c1['steps_run']} steps, extrapolated)" if c1["extrapolated"] else ""
    lines.append(f"\nCase 1 end to end, {c1['agents']} agents, {c1['steps_full']} steps{ext}, "
                 f"median of {c1['repeats']}:")
    for key, label in (("rk45", "DAQP + RK45 plant (default)"), ("rk4", "DAQP + compiled RK4 plant"),
                       ("rk45_2_workers", "DAQP + RK45, 2 workers"), ("rk4_2_workers", "DAQP + RK4, 2 workers"),
                       ("paper_method", "as published: paper, SLSQP, RK45")):
        r = c1[key]
        note = f"  [{r['note']}]" if key == "paper_method" else ""
        lines.append(f"  {label:<30} {r['wall_s']:8.2f} s   real-time x{r['real_time_factor']:7.1f}{note}")
    rt = c1["ratios"]
    lines.append(f"  ratios: rk45/rk4 {rt['rk45_over_rk4']:.2f}, 1 worker/2 workers {rt['rk45_1_over_2_workers']:.2f} "
                 f"(rk45) {rt['rk4_1_over_2_workers']:.2f} (rk4); the paper's method as published / the default "
                 f"(DAQP, RK4) {rt['paper_method_over_default']:.1f} (paired, the same steps window by window: "
                 f"{rt['paper_method_over_default_paired_steps']:.1f})")
    if "rk4_vs_rk45_max_relative_difference" in c1:
        lines.append(f"  rk4 vs rk45 Table V figures: max relative difference "
                     f"{c1['rk4_vs_rk45_max_relative_difference']:.1e}")
    for integ in ("rk45", "rk4"):
        s = ctl[integ]
        lines.append(f"\nController per agent-step, case1 ({integ} plant), µs: median / p99")
        for part in ("controller_total",) + CONTROLLER_PARTS:
            if part not in s:
                lines.append(f"  {part:<24} (in inner_loop below)")
                continue
            lines.append(f"  {part:<24} {s[part]['median']:8.1f} / {s[part]['p99']:8.1f}")
        for part, v in s["of_which"].items():
            lines.append(f"    {part:<22} {v['median']:8.1f} / {v['p99']:8.1f}")
    lines.append(f"\nPlant inner loop, {rep['plant']['unit']}:")
    for key, r in rep["plant"].items():
        if key.startswith("N="):
            lines.append(f"  {key:<6} legacy {r['legacy_python_numpy_rk4']:8.1f}  rk45 solve_ivp {r['rk45_solve_ivp']:8.1f}  "
                         f"rk45 carried (default) {r['rk45_carried']:8.1f}  "
                         f"rk4 compiled {r['rk4_compiled']:6.2f}")
    sc = rep["scaling"]
    lines.append(f"\nScaling: {sc['scenario']}; communication range {sc['communication_range_m']:g} m; "
                 f"{sc['steps']} steps")
    lines.append("  N     step median    p99     real-time   per agent   neighbours   peak memory"
                 "   2 workers: median   p99   speed-up")
    for key, r in sc.items():
        if key.startswith("N="):
            w = r["two_workers"]
            lines.append(f"  {r['agents']:<4} {r['step_ms']['median']:9.2f} ms {r['step_ms']['p99']:8.2f} ms "
                         f"   x{r['real_time_factor']:7.2f}  {r['per_agent_step_us']:7.0f} µs "
                         f"{r['neighbours_in_range_mean']:8.1f}   {r['peak_traced_memory_mb']:8.1f} MB"
                         f"   {w['step_ms']['median']:9.2f} ms {w['step_ms']['p99']:8.2f} ms  {w['speedup']:5.2f}")
    if "startup" in rep:
        lines += format_startup(rep["startup"])
    lines.append(f"\nbench took {rep['bench_wall_s']:.1f} s; peak RSS {rep['peak_rss_mb']:.0f} MB")
    return "\n".join(lines)
