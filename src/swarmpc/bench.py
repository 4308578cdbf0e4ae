"""``swarmpc bench``: how fast the simulator and the controllers are on the machine it runs on.

Four parts, all measured in one process, one after the other (never in parallel, so that the
runs do not compete for the cores):

1. **Case 1 end to end** (3 agents, 1885 steps): wall time of construct + step to the end +
   metrics, with the RK45 plant (the faithful default) and the compiled RK4 plant, repeated and
   interleaved, medians reported; the ``slsqp`` mode (nonconvex OCP, the paper's SQP family) on the
   same scenario with the RK45 plant, whole run, with OpenBLAS limited to one thread
   (:func:`blas_threads`), and over its first steps with OpenBLAS's default threads (extrapolated,
   labelled so). Ratios are against baselines measured in the same run.
2. **Controller time per agent-step** (median, p99), split into QP assembly (everything in the
   agent's MPC update that is not the solver, of which: avoidance rows), solve (the solver call,
   of which: inside DAQP's C code, by its own timers), PID and messaging. Measured by wrapping the controllers'
   methods and the simulator's inner-loop functions with ``time.perf_counter`` from the outside;
   no timing code lives in the controllers.
3. **Plant kernels**: one control interval's inner loop (5 PID updates + 5 plant steps for every
   agent) as it was (a Python call per agent, NumPy RK4), with RK45 today, and compiled RK4.
4. **Scaling**: N = 3, 10, 30, 100 agents on one generated scenario (:func:`grid_scenario`),
   neighbours pruned by a communication range (the project's ``LinkModelTransport`` with
   ``[communication] range``), RK4 plant: median and p99
   swarm step, controller split, peak traced memory, real-time factor.

Nothing here asserts a time; the tests only check that the report is complete and positive.
"""

from __future__ import annotations

import ctypes
import math
import os
import platform
import resource
import statistics
import sys
import time
import tracemalloc
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from . import simulation as simulation_module
from .coordination.transport import LinkModelTransport
from .scenario import Scenario, load_scenario, parse_scenario
from .simulation import Simulation

perf = time.perf_counter

#: Categories of controller time per agent-step (seconds, summed over the calls of that agent-step).
CONTROLLER_PARTS = ("qp_assembly", "solve", "pid", "messaging")
DETAIL_PARTS = ("avoidance_rows", "solve_in_daqp", "plant", "inner_loop", "simulator")


# -- scenarios and transport ---------------------------------------------------------------------
def grid_scenario(n: int, steps: int, *, spacing: float = 1.0, dt: float = 0.02,
                  comm_range: float | None = None) -> Scenario:
    """N agents on a square grid ``spacing`` m apart on the ground (z = 0), ceil(sqrt N) per row,
    centred on the origin, all following one line reference that starts 2 m above the grid centre
    and moves at (1.0, 0.5, -0.1) m/s (NED: climbing); links limited to ``comm_range`` m
    (``[communication] range``) if given. Default controller settings otherwise."""
    cols = math.ceil(math.sqrt(n))
    starts = []
    for idx in range(n):
        row, col = divmod(idx, cols)
        starts.append([(col - (cols - 1) / 2) * spacing, (row - (math.ceil(n / cols) - 1) / 2) * spacing, 0.0])
    data = {
        "name": f"grid{n}",
        "description": f"{n} agents on a {spacing:g} m grid following a line",
        "duration": round(steps * dt, 10),
        "dt": dt,
        "reference": {"type": "line", "start": [0.0, 0.0, -2.0], "velocity": [1.0, 0.5, -0.1]},
        "agents": [{"start": s} for s in starts],
    }
    if comm_range is not None:
        data["communication"] = {"range": comm_range}
    return parse_scenario(data, f"grid scenario N={n}")


def truncated(scenario: Scenario, steps: int) -> Scenario:
    """The same scenario stopped after ``steps`` control steps (the first steps are unchanged)."""
    data = scenario.model_dump(mode="json")
    data["duration"] = round(steps * scenario.dt, 10)
    return parse_scenario(data, f"{scenario.name} (first {steps} steps)")


@contextmanager
def blas_threads(n: int) -> Iterator[dict[str, int]]:
    """Limit every OpenBLAS loaded in this process (NumPy's and SciPy's) to ``n`` threads, restoring
    the previous counts after; yields {library: previous count}. Found through /proc/self/maps and
    called through ctypes (what threadpoolctl does); a no-op where that is not available.

    Why: SciPy's SLSQP calls BLAS on small matrices, and OpenBLAS's default of one thread per core
    then spins waiting for a core that another process is using: measured here 10x slower for the
    ``slsqp`` mode when the other core was busy (no effect on the DAQP path)."""
    found: list[tuple[str, Callable, Callable]] = []
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            paths = sorted({ln.split()[-1] for ln in fh if "openblas" in ln.lower() and ln.split()[-1].startswith("/")})
    except OSError:
        paths = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in ("scipy_openblas", "openblas"):
            for suffix in ("", "64_"):
                get = getattr(lib, f"{name}_get_num_threads{suffix}", None)
                put = getattr(lib, f"{name}_set_num_threads{suffix}", None)
                if get is not None and put is not None:
                    found.append((path, get, put))
                    break
            else:
                continue
            break
    previous = {path: int(get()) for path, get, _ in found}
    try:
        for _, _, put in found:
            put(n)
        yield previous
    finally:
        for path, _, put in found:
            put(previous[path])


# -- instrumentation ---------------------------------------------------------------------------
@dataclass
class Probe:
    """Per-(step, agent) accumulators of wall time in seconds, filled by the wrappers below."""

    steps: int
    n: int
    k: int = 0
    agent: int = 0
    t: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = ("update", "solve", "solve_in_daqp", "avoidance_rows", "messaging", "pid", "plant", "inner_loop")
        self.t = {name: np.zeros((self.steps, self.n)) for name in names}
        self.step_time = np.zeros(self.steps)

    def add(self, name: str, dt: float, agent: int | None = None) -> None:
        self.t[name][self.k, self.agent if agent is None else agent] += dt

    def spread(self, name: str, dt: float) -> None:
        """A batched call for all agents: its time shared equally among them."""
        self.t[name][self.k, :] += dt / self.n


def _timed(fn: Callable, on_done: Callable[[float, tuple], None], before: Callable[[tuple], None] | None = None):
    def wrapper(*args, **kwargs):
        if before is not None:
            before(args)
        t0 = perf()
        try:
            return fn(*args, **kwargs)
        finally:
            on_done(perf() - t0, args)

    wrapper.__wrapped__ = fn
    return wrapper


@contextmanager
def instrumented(sim: Simulation, probe: Probe) -> Iterator[Probe]:
    """Wrap ``sim``'s agents, solvers, transport and inner-loop functions with timers (restored after)."""
    for i, agent in enumerate(sim.agents):
        def set_agent(_args, i=i):
            probe.agent = i

        agent.update = _timed(agent.update, lambda dt, _a: probe.add("update", dt), set_agent)
        agent.constraints = _timed(agent.constraints, lambda dt, _a: probe.add("avoidance_rows", dt))
        agent.message = _timed(agent.message, lambda dt, _a, i=i: probe.add("messaging", dt, i))
        solvers = {id(s): s for s in (agent.altitude.solver, agent.planar.solver)}
        for solver in solvers.values():
            def solved(dt, _a, solver=solver):
                probe.add("solve", dt)
                probe.add("solve_in_daqp", getattr(solver, "last_c_time", 0.0))  # DAQP's own C timers

            solver.solve = _timed(solver.solve, solved)
    tr = sim.transport
    tr.publish = _timed(tr.publish, lambda dt, a: probe.add("messaging", dt, a[0].sender))
    tr.receive = _timed(tr.receive, lambda dt, a: probe.add("messaging", dt, a[0]))
    tr.end_step = _timed(tr.end_step, lambda dt, _a: probe.spread("messaging", dt))
    patches = {
        (simulation_module, "pid_step"): lambda dt, _a: probe.spread("pid", dt),
        (simulation_module, "plant_step"): lambda dt, _a: probe.spread("plant", dt),
        (simulation_module, "pid_rk4_substeps"): lambda dt, _a: probe.spread("inner_loop", dt),
    }
    saved = {key: getattr(*key) for key in patches}
    try:
        for (mod, name), done in patches.items():
            setattr(mod, name, _timed(getattr(mod, name), done))
        yield probe
    finally:
        for (mod, name), value in saved.items():
            setattr(mod, name, value)


def profile_run(sim: Simulation, steps: int) -> Probe:
    """Step ``sim`` ``steps`` times with every part timed; returns the probe."""
    probe = Probe(steps, sim.n)
    with instrumented(sim, probe):
        for k in range(steps):
            probe.k = k
            t0 = perf()
            sim.step()
            probe.step_time[k] = perf() - t0
    return probe


def _stats(values: np.ndarray, scale: float = 1e6) -> dict[str, float]:
    v = np.asarray(values, dtype=float).ravel()
    return {"median": float(np.median(v) * scale), "p99": float(np.percentile(v, 99) * scale),
            "mean": float(np.mean(v) * scale)}


def controller_split(probe: Probe, skip: int = 1) -> dict:
    """Per agent-step parts in µs (median, p99, mean), from step ``skip`` on (step 0 is the first,
    cold solve). ``simulator`` is the rest of each step (sensing, recording, bookkeeping) divided
    by N: a per-step figure, not per agent."""
    t = {name: arr[skip:] for name, arr in probe.t.items()}
    parts = {
        "qp_assembly": t["update"] - t["solve"],
        "solve": t["solve"],
        "pid": t["pid"],
        "messaging": t["messaging"],
    }
    fused = not np.any(t["pid"] > 0)
    if fused:  # rk4: the PID runs inside the compiled inner loop, timed with the plant
        del parts["pid"]
    total = sum(parts.values())
    accounted = (total + t["plant"] + t["inner_loop"]).sum(axis=1)  # per step, all agents
    simulator = np.maximum(probe.step_time[skip:] - accounted, 0.0) / probe.n  # per step: an average agent
    details = {
        "avoidance_rows": t["avoidance_rows"],
        "solve_in_daqp": t["solve_in_daqp"],
        "plant": t["plant"],
        "inner_loop": t["inner_loop"],
        "simulator": simulator,
    }
    out = {"unit": "us per agent-step", "controller_total": _stats(total)}
    out.update({name: _stats(v) for name, v in parts.items()})
    if fused:
        out["pid_note"] = "PID fused with the RK4 plant in one compiled call: see of_which.inner_loop"
    out["of_which"] = {name: _stats(v) for name, v in details.items() if np.any(v > 0)}
    return out


# -- end-to-end runs ----------------------------------------------------------------------------
@dataclass
class RunTiming:
    wall_s: float
    step_times: np.ndarray
    construct_s: float
    metrics: dict


def timed_run(scenario: Scenario, *, integrator: str | None = None, solver: str | None = None,
              steps: int | None = None, transport_factory=None, with_result: bool = True) -> RunTiming:
    """Construct, step (all steps, or the first ``steps``), and compute the result; wall time of all."""
    total = scenario.steps + 1 if steps is None else min(steps, scenario.steps + 1)
    t0 = perf()
    transport = transport_factory(len(scenario.agents)) if transport_factory else None
    sim = Simulation(scenario, integrator=integrator, solver=solver, transport=transport)
    t1 = perf()
    step_times = np.zeros(total)
    for k in range(total):
        s0 = perf()
        sim.step()
        step_times[k] = perf() - s0
    metrics = {}
    if with_result:
        res = sim.result(perf() - t1)
        metrics = {key: res.metrics[key] for key in ("mse", "mean_distance", "min_separation", "collisions")}
    return RunTiming(perf() - t0, step_times, t1 - t0, metrics)


def _median(values) -> float:
    return float(statistics.median(values))


def bench_case1(repeats: int, steps: int | None, slsqp_steps: int | None, slsqp_default_steps: int, log) -> dict:
    """Case 1 with rk45, rk4 (interleaved, ``repeats`` each) and slsqp: whole (or ``slsqp_steps``
    step() calls) with OpenBLAS at 1 thread, and ``slsqp_default_steps`` with its default threads."""
    sc = load_scenario("case1")
    full = sc.steps + 1  # step() calls: k = 0..K, the plant advanced K times
    if steps is not None and steps < full:
        sc = truncated(sc, steps - 1)
    run_steps = sc.steps + 1
    runs: dict[str, list[RunTiming]] = {"rk45": [], "rk4": []}
    for r in range(repeats):
        for integ in ("rk45", "rk4"):
            rt = timed_run(sc, integrator=integ)
            runs[integ].append(rt)
            log(f"case1 {integ} run {r + 1}/{repeats}: {rt.wall_s:.2f} s")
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
    # slsqp: the paper's SQP family, RK45 plant. Headline: OpenBLAS at 1 thread (its best case
    # here), the whole run unless slsqp_steps is given; then a window with the default threads.
    def slsqp(window: int, threads: int | None) -> dict:
        window = min(window, run_steps)
        if threads is None:
            rt = timed_run(sc, integrator="rk45", solver="slsqp", steps=window, with_result=window == run_steps)
        else:
            with blas_threads(threads):
                rt = timed_run(sc, integrator="rk45", solver="slsqp", steps=window, with_result=window == run_steps)
        label = "default" if threads is None else str(threads)
        log(f"case1 slsqp (OpenBLAS threads: {label}), {window} steps: {rt.wall_s:.2f} s")
        wall = rt.wall_s * scale if window == run_steps else rt.construct_s + float(np.mean(rt.step_times)) * full
        daqp = _median([r.construct_s + float(np.sum(r.step_times[:window])) for r in runs["rk45"]])
        return {
            "integrator": "rk45", "openblas_threads": label, "steps_run": window - 1, "steps_full": full - 1,
            "extrapolated": window < full, "wall_s": wall, "wall_run_s": rt.wall_s,
            "step_ms": _stats(rt.step_times, 1e3), "real_time_factor": sim_time / wall,
            "over_daqp_rk45_same_steps": (rt.construct_s + float(np.sum(rt.step_times))) / daqp,
            "note": (f"first {window} of {full} steps run, wall extrapolated linearly to all {full}"
                     if window < full else "whole run"),
            "metrics": rt.metrics,
        }

    out["slsqp"] = slsqp(run_steps if slsqp_steps is None else slsqp_steps, 1)
    out["slsqp_default_blas_threads"] = slsqp(slsqp_default_steps, None)
    slsqp_full = out["slsqp"]["wall_s"]
    out["ratios"] = {
        "rk45_over_rk4": out["rk45"]["wall_s"] / out["rk4"]["wall_s"],
        "slsqp_over_rk45": slsqp_full / out["rk45"]["wall_s"],
        "slsqp_over_rk4": slsqp_full / out["rk4"]["wall_s"],
        "slsqp_over_daqp_same_steps": out["slsqp"]["over_daqp_rk45_same_steps"],
        "slsqp_default_blas_over_rk4": out["slsqp_default_blas_threads"]["wall_s"] / out["rk4"]["wall_s"],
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


# -- plant kernels ----------------------------------------------------------------------------
def bench_plant(ns: tuple[int, ...], repeats: int) -> dict:
    """One control interval's inner loop (rate_multiple PID updates + plant steps) for N agents."""
    from .control.attitude import AttitudePID
    from .dynamics.compiled import plant_arrays
    from .dynamics.integrators import PlantInputs, step_rk4_numpy, step_rk45
    from .dynamics.rigid_body import euler_rates
    from .dynamics.state import ANG
    from .dynamics.vehicle import TABLE_I
    from .inner_loop import pid_rk4_substeps, pid_step

    sc = load_scenario("case1")
    cfg = sc.attitude
    sub = cfg.rate_multiple
    dt_in = sc.dt / sub
    rng = np.random.default_rng(0)
    out: dict = {"unit": "us per agent-step (one control step: "
                 f"{sub} PID updates + {sub} plant steps of {dt_in * 1e3:g} ms)"}
    for n in ns:
        states0 = np.zeros((n, 12))
        states0[:, 3:5] = rng.uniform(-0.1, 0.1, (n, 2))
        states0[:, 6:] = rng.uniform(-0.5, 0.5, (n, 6))
        thrust = np.full(n, 9.81)
        setpoints = rng.uniform(-0.1, 0.1, (n, 3))
        pids = [AttitudePID(cfg, dt_in) for _ in range(n)]
        kp, ki, kd = (np.array([getattr(p, g) for p in pids]) for g in ("kp", "ki", "kd"))
        lim = (cfg.integral_limit, cfg.torque_limit)

        def legacy():  # as before: a Python call per agent for the PID, NumPy RK4
            s = states0.copy()
            for _ in range(sub):
                torque = np.array([p.update(s[i, ANG], euler_rates(s[i : i + 1])[0], setpoints[i])
                                   for i, p in enumerate(pids)])
                s = step_rk4_numpy(s, PlantInputs(thrust, torque), dt_in, TABLE_I)

        def rk45():  # today's default: compiled PID for all agents, solve_ivp RK45
            s, integral = states0.copy(), np.zeros((n, 3))
            for _ in range(sub):
                torque = pid_step(s, setpoints, integral, kp, ki, kd, dt_in, *lim)
                s = np.ascontiguousarray(step_rk45(s, PlantInputs(thrust, torque), dt_in, TABLE_I))

        def rk4():  # one compiled call
            s, integral = states0.copy(), np.zeros((n, 3))
            pid_rk4_substeps(s, thrust, setpoints, integral, kp, ki, kd, dt_in, *lim, sub,
                             *plant_arrays(TABLE_I), np.zeros((0, 3)), False)

        res = {}
        for name, fn, reps in (("legacy_python_numpy_rk4", legacy, max(3, repeats // 10)),
                               ("rk45_solve_ivp", rk45, max(3, repeats // 10)), ("rk4_compiled", rk4, repeats)):
            fn()
            times = []
            for _ in range(reps):
                t0 = perf()
                fn()
                times.append(perf() - t0)
            res[name] = float(np.median(times)) / n * 1e6
        res["speedup_rk4_compiled_over_legacy"] = res["legacy_python_numpy_rk4"] / res["rk4_compiled"]
        res["speedup_rk4_compiled_over_rk45"] = res["rk45_solve_ivp"] / res["rk4_compiled"]
        out[f"N={n}"] = res
    return out


# -- scaling -------------------------------------------------------------------------------------
def bench_scaling(ns: tuple[int, ...], steps: int, comm_range: float, trace_steps: int, log) -> dict:
    """Median/p99 swarm step, controller split and memory for N agents on :func:`grid_scenario`."""
    out: dict = {
        "scenario": ("N agents on a square grid 1 m apart at z = 0, ceil(sqrt N) per row, one line reference "
                     "from (0, 0, -2) m at (1.0, 0.5, -0.1) m/s; safe formulation, DAQP, RK4 plant; "
                     "LinkModelTransport with [communication] range"),
        "communication_range_m": comm_range, "steps": steps,
        "memory": "tracemalloc peak (Python + NumPy allocations) over construction and the first "
                  f"{trace_steps} steps of a second run of the same scenario (buffers for all steps included)",
    }
    for n in ns:
        sc = grid_scenario(n, steps - 1, comm_range=comm_range)
        sim = Simulation(sc, integrator="rk4", transport=LinkModelTransport(n, sc.communication))
        t0 = perf()
        probe = profile_run(sim, steps)
        wall = perf() - t0
        step = probe.step_time[1:]
        pos = sim.states[:, :3]
        dist = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        links = int(np.sum(dist <= comm_range) - n)  # ordered pairs in range at the end
        tracemalloc.start()
        traced = Simulation(sc, integrator="rk4", transport=LinkModelTransport(n, sc.communication))
        for _ in range(min(trace_steps, steps)):
            traced.step()
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        del traced
        med = float(np.median(step))
        out[f"N={n}"] = {
            "agents": n, "wall_s": wall, "step_ms": _stats(step, 1e3),
            "real_time_factor": sc.dt / med, "per_agent_step_us": med / n * 1e6,
            "neighbours_in_range_mean": links / n,
            "controller": controller_split(probe),
            "peak_traced_memory_mb": peak / 2**20,
        }
        log(f"scaling N={n}: median step {med * 1e3:.2f} ms, p99 {np.percentile(step, 99) * 1e3:.2f} ms, "
            f"{links / n:.1f} neighbours in range, peak {peak / 2**20:.1f} MB")
    return out


# -- the whole report -----------------------------------------------------------------------------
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
    import numba
    import scipy

    from importlib.metadata import version

    return {
        "cpu": cpu, "cores": os.cpu_count(), "python": sys.version.split()[0], "platform": platform.platform(),
        "numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__, "daqp": version("daqp"),
        "load_average_at_start": list(os.getloadavg()),
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


@dataclass(frozen=True)
class BenchConfig:
    quick: bool = False
    repeats: int = 3
    case1_steps: int | None = None  #: None: the whole run
    slsqp_steps: int | None = None  #: None: the whole run
    slsqp_default_steps: int = 250
    controller_steps: int | None = None
    plant_ns: tuple[int, ...] = (3, 100)
    plant_repeats: int = 200
    scaling_ns: tuple[int, ...] = (3, 10, 30, 100)
    scaling_steps: int = 100
    trace_steps: int = 10
    comm_range: float = 3.0

    @classmethod
    def quick_config(cls) -> "BenchConfig":
        return cls(quick=True, repeats=1, case1_steps=40, slsqp_steps=4, slsqp_default_steps=4, controller_steps=30, plant_ns=(3,),
                   plant_repeats=20, scaling_ns=(3, 10), scaling_steps=12, trace_steps=3)


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernels and import everything; seconds taken."""
    t0 = perf()
    sc = truncated(load_scenario("case1"), 3)
    for integ in ("rk45", "rk4"):
        timed_run(sc, integrator=integ)
    return perf() - t0


def run_bench(config: BenchConfig | None = None, log: Callable[[str], None] | None = None) -> dict:
    """Run every part and return the report (a JSON-able dict)."""
    cfg = config or BenchConfig()
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    t_start = perf()
    report: dict = {"machine": machine_info(), "quick": cfg.quick}
    report["warm_up_s"] = warm_up()
    log(f"warm-up (imports, numba kernels): {report['warm_up_s']:.2f} s")
    report["case1"] = bench_case1(cfg.repeats, cfg.case1_steps, cfg.slsqp_steps, cfg.slsqp_default_steps, log)
    report["controller"] = bench_controller(cfg.controller_steps, log)
    report["plant"] = bench_plant(cfg.plant_ns, cfg.plant_repeats)
    report["scaling"] = bench_scaling(cfg.scaling_ns, cfg.scaling_steps, cfg.comm_range, cfg.trace_steps, log)
    report["machine"]["load_average_at_end"] = list(os.getloadavg())
    report["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    report["bench_wall_s"] = perf() - t_start
    return report


def format_report(rep: dict) -> str:
    """A plain-text summary of :func:`run_bench`'s report."""
    m, c1, ctl = rep["machine"], rep["case1"], rep["controller"]
    lines = [f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numba {m['numba']}, "
             f"load average {m['load_average_at_start'][0]:.2f} at start"]
    ext = f" (first {c1['steps_run']} steps, extrapolated)" if c1["extrapolated"] else ""
    lines.append(f"\nCase 1 end to end, {c1['agents']} agents, {c1['steps_full']} steps{ext}, "
                 f"median of {c1['repeats']}:")
    for key, label in (("rk45", "DAQP + RK45 plant (default)"), ("rk4", "DAQP + compiled RK4 plant"),
                       ("slsqp", "SLSQP + RK45, 1 BLAS thread"),
                       ("slsqp_default_blas_threads", "SLSQP + RK45, default threads")):
        r = c1[key]
        note = f"  [{r['note']}]" if key.startswith("slsqp") else ""
        lines.append(f"  {label:<30} {r['wall_s']:8.2f} s   real-time x{r['real_time_factor']:7.1f}{note}")
    rt = c1["ratios"]
    lines.append(f"  ratios: rk45/rk4 {rt['rk45_over_rk4']:.2f}, slsqp/rk45 {rt['slsqp_over_rk45']:.1f}, "
                 f"slsqp/rk4 {rt['slsqp_over_rk4']:.1f}, slsqp/daqp over the same steps {rt['slsqp_over_daqp_same_steps']:.1f}, "
                 f"slsqp (default BLAS threads)/rk4 {rt['slsqp_default_blas_over_rk4']:.1f}")
    if "rk4_vs_rk45_max_relative_difference" in c1:
        lines.append(f"  rk4 vs rk45 Table V figures: max relative difference "
                     f"{c1['rk4_vs_rk45_max_relative_difference']:.1e}")
    for integ in ("rk45", "rk4"):
        s = ctl[integ]
        lines.append(f"\nController per agent-step, case1 ({integ} plant), µs: median / p99")
        for part in ("controller_total",) + CONTROLLER_PARTS:
            if part not in s:
                lines.append(f"  {part:<18} (in inner_loop below)")
                continue
            lines.append(f"  {part:<18} {s[part]['median']:8.1f} / {s[part]['p99']:8.1f}")
        for part, v in s["of_which"].items():
            lines.append(f"    {part:<16} {v['median']:8.1f} / {v['p99']:8.1f}")
    lines.append(f"\nPlant inner loop, {rep['plant']['unit']}:")
    for key, r in rep["plant"].items():
        if key.startswith("N="):
            lines.append(f"  {key:<6} legacy {r['legacy_python_numpy_rk4']:8.1f}  rk45 {r['rk45_solve_ivp']:8.1f}  "
                         f"rk4 compiled {r['rk4_compiled']:6.2f}")
    sc = rep["scaling"]
    lines.append(f"\nScaling: {sc['scenario']}; communication range {sc['communication_range_m']:g} m; "
                 f"{sc['steps']} steps")
    lines.append("  N     step median    p99     real-time   per agent   neighbours   peak memory")
    for key, r in sc.items():
        if key.startswith("N="):
            lines.append(f"  {r['agents']:<4} {r['step_ms']['median']:9.2f} ms {r['step_ms']['p99']:8.2f} ms "
                         f"   x{r['real_time_factor']:7.2f}  {r['per_agent_step_us']:7.0f} µs "
                         f"{r['neighbours_in_range_mean']:8.1f}   {r['peak_traced_memory_mb']:8.1f} MB")
    lines.append(f"\nbench took {rep['bench_wall_s']:.1f} s; peak RSS {rep['peak_rss_mb']:.0f} MB")
    return "\n".join(lines)
