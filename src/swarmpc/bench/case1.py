"""Case 1 end to end (rk45, rk4, the paper's method as published) and the controller split on Case 1."""

from __future__ import annotations

import statistics
from dataclasses import dataclass

import numpy as np

from ..control import qp as qp_module
from ..control.qp import blas_threads
from ..scenario import Scenario, load_scenario
from ..simulation import Simulation
from .probe import _stats, controller_split, perf, profile_run
from .scenarios import truncated


@dataclass
class RunTiming:
    wall_s: float
    step_times: np.ndarray
    construct_s: float
    metrics: dict


def table_v(res) -> dict:
    """The result's Table V figures (and safety counts) that the bench reports per run."""
    return {key: res.metrics[key] for key in ("mse", "mean_distance", "min_separation", "collisions")}


def timed_run(scenario: Scenario, *, integrator: str | None = None, solver: str | None = None,
              steps: int | None = None, transport_factory=None, with_result: bool = True,
              workers: int = 1) -> RunTiming:
    """Construct, step (all steps, or the first ``steps``), and compute the result; wall time of all
    (with ``workers`` processes for the controllers: starting them is part of the construction)."""
    total = scenario.steps + 1 if steps is None else min(steps, scenario.steps + 1)
    t0 = perf()
    transport = transport_factory(len(scenario.agents)) if transport_factory else None
    sim = Simulation(scenario, integrator=integrator, solver=solver, transport=transport, workers=workers)
    t1 = perf()
    step_times = np.zeros(total)
    for k in range(total):
        s0 = perf()
        sim.step()
        step_times[k] = perf() - s0
    sim.fleet.close()
    metrics = {}
    if with_result:
        res = sim.result(perf() - t1)
        metrics = table_v(res)
    return RunTiming(perf() - t0, step_times, t1 - t0, metrics)


def paired_run(slow: Scenario, slow_kw: dict, fast: Scenario, fast_kw: dict, steps: int,
               window: int = 50) -> tuple[RunTiming, np.ndarray]:
    """Two runs stepped in turns: ``window`` step() calls of the slow one (``slow`` with
    ``slow_kw`` for Simulation), then the same steps of the fast one, and so on for ``steps``
    calls. Returns the slow run's timing (its construction, steps and result; the fast run's time
    left out) and the fast run's step times. Steps k..k+window of both are measured within about
    a second of each other, so their ratio does not depend on which phase of a shared machine each
    run met."""
    t0 = perf()
    sim = Simulation(slow, **slow_kw)
    construct = perf() - t0
    other = Simulation(fast, **fast_kw)
    slow_steps, fast_steps = np.zeros(steps), np.zeros(steps)
    for start in range(0, steps, window):
        for run, times in ((sim, slow_steps), (other, fast_steps)):
            for k in range(start, min(start + window, steps)):
                s0 = perf()
                run.step()
                times[k] = perf() - s0
    r0 = perf()
    metrics = {}
    if steps == slow.steps + 1:
        metrics = table_v(sim.result(float(np.sum(slow_steps))))
    wall = construct + float(np.sum(slow_steps)) + perf() - r0
    return RunTiming(wall, slow_steps, construct, metrics), fast_steps


def paper_method(scenario: Scenario) -> Scenario:
    """The paper's method as published: ``--preset paper --solver slsqp`` (the keep-out rows with
    true distances, SciPy's SLSQP for the SQP of fmincon) and the RK45 plant (ode45)."""
    from ..scenario import parse_scenario
    from ..scenario.presets import change_preset

    data = change_preset(scenario.model_dump(mode="json"), "paper")
    data["simulation"]["solver"], data["simulation"]["integrator"] = "slsqp", "rk45"
    return parse_scenario(data, "bench")


def _median(values) -> float:
    return float(statistics.median(values))


def bench_case1(repeats: int, steps: int | None, paper_steps: int | None, log) -> dict:
    """Case 1 with rk45 and rk4 (interleaved, ``repeats`` each, with 1 and 2 workers), and the
    paper's method as published against the default (DAQP, RK4), paired (:func:`paired_run`):
    the whole run, or its first ``paper_steps`` step() calls."""
    sc = load_scenario("case1")
    full = sc.steps + 1  # step() calls: k = 0..K, the plant advanced K times
    if steps is not None and steps < full:
        sc = truncated(sc, steps - 1)
    run_steps = sc.steps + 1
    setups = {"rk45": ("rk45", 1), "rk4": ("rk4", 1), "rk45_2_workers": ("rk45", 2), "rk4_2_workers": ("rk4", 2)}
    runs: dict[str, list[RunTiming]] = {key: [] for key in setups}
    for r in range(repeats):
        for key, (integ, workers) in setups.items():
            rt = timed_run(sc, integrator=integ, workers=workers)
            runs[key].append(rt)
            log(f"case1 {key} run {r + 1}/{repeats}: {rt.wall_s:.2f} s")
    scale = full / run_steps  # 1 unless --quick ran only the first steps
    out: dict = {
        "scenario": "case1", "agents": len(sc.agents), "steps_full": full - 1, "steps_run": run_steps - 1,
        "extrapolated": run_steps < full, "repeats": repeats,
        "definition": "wall time of Simulation(...) + every step + result() (metrics), median over repeats",
    }
    sim_time = (full - 1) * sc.dt
    for integ, rts in runs.items():
        wall = _median([rt.wall_s for rt in rts]) * scale
        steps_med = np.median(np.stack([rt.step_times for rt in rts]), axis=0)
        out[integ] = {
            "wall_s": wall, "walls_s": [rt.wall_s * scale for rt in rts],
            "step_ms": _stats(steps_med[1:], 1e3) if steps_med.size > 1 else _stats(steps_med, 1e3),
            "real_time_factor": sim_time / wall, "metrics": rts[0].metrics,
        }
    # the paper's method as published (paper preset, SLSQP, RK45) against the default (DAQP, RK4),
    # stepped window by window in one process: the whole run unless paper_steps is given
    window = min(run_steps if paper_steps is None else paper_steps, run_steps)
    with blas_threads(qp_module.SLSQP_BLAS_THREADS):
        rt, fast_steps = paired_run(paper_method(sc), {}, sc, {"integrator": "rk4"}, window)
    log(f"case1 as published (paper preset, SLSQP, RK45), {window} steps: {rt.wall_s:.2f} s")
    wall = rt.wall_s * scale if window == run_steps else rt.construct_s + float(np.mean(rt.step_times)) * full
    out["paper_method"] = {
        "what": "preset paper, solver slsqp, integrator rk45", "steps_run": window - 1, "steps_full": full - 1,
        "extrapolated": window < full, "wall_s": wall, "wall_run_s": rt.wall_s,
        "step_ms": _stats(rt.step_times, 1e3), "real_time_factor": sim_time / wall,
        "paired_default_step_ms": _stats(fast_steps, 1e3),
        "note": (f"first {window} of {full} steps run, wall extrapolated linearly to all {full}"
                 if window < full else "whole run"),
        "metrics": rt.metrics,
    }
    out["ratios"] = {
        "rk45_over_rk4": out["rk45"]["wall_s"] / out["rk4"]["wall_s"],
        "rk45_1_over_2_workers": out["rk45"]["wall_s"] / out["rk45_2_workers"]["wall_s"],
        "rk4_1_over_2_workers": out["rk4"]["wall_s"] / out["rk4_2_workers"]["wall_s"],
        "paper_method_over_default": wall / out["rk4"]["wall_s"],
        "paper_method_over_default_paired_steps": float(np.sum(rt.step_times) / np.sum(fast_steps)),
    }
    m45, m4 = out["rk45"]["metrics"], out["rk4"]["metrics"]
    if m45 and m4:
        out["rk4_vs_rk45_max_relative_difference"] = max(
            max(abs(m4["mse"][a] / m45["mse"][a] - 1.0) for a in "xyz"),
            max(abs(d4 / d45 - 1.0) for d4, d45 in zip(m4["mean_distance"], m45["mean_distance"])),
        )
    return out


def bench_controller(steps: int | None, log) -> dict:
    """Case 1 with every part timed: RK45 plant (PID timed on its own), and RK4 (fused inner loop)."""
    sc = load_scenario("case1")
    total = sc.steps + 1 if steps is None else min(steps, sc.steps + 1)
    out = {"scenario": "case1", "steps": total, "method": "time.perf_counter wrappers around the agents' "
           "update/constraints/message, the solver's solve (of which DAQP's own C setup+solve timers), the transport and the simulator's "
           "PID/plant functions; step 0 (cold) excluded"}
    for integ in ("rk45", "rk4"):
        sim = Simulation(sc, integrator=integ)
        t0 = perf()
        probe = profile_run(sim, total)
        wall = perf() - t0
        log(f"controller split, case1 {integ}, {total} steps: {wall:.2f} s")
        out[integ] = controller_split(probe)
        out[integ]["instrumented_wall_s"] = wall
    return out
