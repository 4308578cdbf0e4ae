"""The plant inner loop and the scaling runs (N agents on the grid scenario)."""

from __future__ import annotations

import tracemalloc

import numpy as np

from ..coordination.transport import LinkModelTransport
from ..scenario import load_scenario
from ..simulation import Simulation
from .probe import _stats, controller_split, perf, profile_run
from .scenarios import grid_scenario


def bench_plant(ns: tuple[int, ...], repeats: int) -> dict:
    """One control interval's inner loop (rate_multiple PID updates + plant steps) for N agents."""
    from ..control.attitude import AttitudePID
    from ..kernels.plant import plant_arrays
    from ..dynamics.integrators import PlantInputs, step_rk4_numpy
    from ..dynamics.rk45_plant import RK45Plant, step_rk45
    from ..dynamics.rigid_body import euler_rates
    from ..dynamics.state import ANG
    from ..dynamics.vehicle import TABLE_I
    from ..kernels.inner_loop import pid_rk4_substeps, pid_step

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

        def rk45():  # compiled PID for all agents, solve_ivp RK45 from scratch per sub-step
            s, integral = states0.copy(), np.zeros((n, 3))
            for _ in range(sub):
                torque = pid_step(s, setpoints, integral, kp, ki, kd, dt_in, *lim)
                s = np.ascontiguousarray(step_rk45(s, PlantInputs(thrust, torque), dt_in, TABLE_I))

        carried = RK45Plant(TABLE_I)

        def rk45_plant():  # the simulator's default: one SciPy RK45 for the run, the step size carried
            s, integral = states0.copy(), np.zeros((n, 3))
            for _ in range(sub):
                torque = pid_step(s, setpoints, integral, kp, ki, kd, dt_in, *lim)
                s = carried.step(s, PlantInputs(thrust, torque), dt_in)

        def rk4():  # one compiled call
            s, integral = states0.copy(), np.zeros((n, 3))
            pid_rk4_substeps(s, thrust, setpoints, integral, kp, ki, kd, dt_in, *lim, sub,
                             *plant_arrays(TABLE_I), np.zeros((0, 3)), False)

        res = {}
        for name, fn, reps in (("legacy_python_numpy_rk4", legacy, max(3, repeats // 10)),
                               ("rk45_solve_ivp", rk45, max(3, repeats // 10)),
                               ("rk45_carried", rk45_plant, max(3, repeats // 10)), ("rk4_compiled", rk4, repeats)):
            fn()
            times = []
            for _ in range(reps):
                t0 = perf()
                fn()
                times.append(perf() - t0)
            res[name] = float(np.median(times)) / n * 1e6
        res["speedup_rk4_compiled_over_legacy"] = res["legacy_python_numpy_rk4"] / res["rk4_compiled"]
        res["speedup_rk4_compiled_over_rk45"] = res["rk45_carried"] / res["rk4_compiled"]
        out[f"N={n}"] = res
    return out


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
        sim2 = Simulation(sc, integrator="rk4", transport=LinkModelTransport(n, sc.communication), workers=2)
        step2 = np.zeros(steps)
        for k in range(steps):  # the same run, the controllers in two processes (no probe: plain steps)
            t0 = perf()
            sim2.step()
            step2[k] = perf() - t0
        sim2.fleet.close()
        med2 = float(np.median(step2[1:]))
        out[f"N={n}"] = {
            "agents": n, "wall_s": wall, "step_ms": _stats(step, 1e3),
            "real_time_factor": sc.dt / med, "per_agent_step_us": med / n * 1e6,
            "neighbours_in_range_mean": links / n,
            "controller": controller_split(probe),
            "peak_traced_memory_mb": peak / 2**20,
            "two_workers": {"step_ms": _stats(step2[1:], 1e3), "real_time_factor": sc.dt / med2,
                            "speedup": med / med2},
        }
        log(f"scaling N={n}: median step {med * 1e3:.2f} ms (2 workers {med2 * 1e3:.2f} ms), "
            f"p99 {np.percentile(step, 99) * 1e3:.2f} ms, "
            f"{links / n:.1f} neighbours in range, peak {peak / 2**20:.1f} MB")
    return out
