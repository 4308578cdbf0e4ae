"""Instrumentation: wall-clock wrappers around the controllers, solvers, transport and the
simulator's inner-loop functions (installed from the outside, removed after), and the
controller split computed from them."""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import partial
from typing import Callable, Iterator

import numpy as np

from .. import simulation as simulation_module
from ..control import cascade as cascade_module
from ..simulation import Simulation

perf = time.perf_counter

#: Categories of controller time per agent-step (seconds, summed over the calls of that agent-step).
CONTROLLER_PARTS = ("qp_assembly", "solve", "pid", "messaging")
DETAIL_PARTS = ("avoidance_rows", "solve_in_daqp", "daqp_setup_planar", "compiled_step_altitude",
                "compiled_step_planar", "compiled_call", "plant", "inner_loop", "simulator", "sensing", "recording")


class _Overhead:
    """Seconds the wrappers spent on themselves (their entry, their bookkeeping), so far: a timed
    call inside another (a solve inside ``update``) must not add its wrapper's cost to the outer one."""

    def __init__(self) -> None:
        self.spent = 0.0


@dataclass
class Probe:
    """Per-(step, agent) accumulators of wall time in seconds, filled by the wrappers below."""

    steps: int
    n: int
    k: int = 0
    agent: int = 0
    t: dict[str, np.ndarray] = field(default_factory=dict)
    overhead: _Overhead = field(default_factory=_Overhead)  # the wrappers' own cost (not in any part)

    def __post_init__(self) -> None:
        names = ("update", "solve", "solve_in_daqp", "daqp_setup_planar", "avoidance_rows", "compiled_step_altitude",
                 "compiled_step_planar", "compiled_call", "messaging", "pid", "plant", "inner_loop", "sensing",
                 "recording")
        self.t = {name: np.zeros((self.steps, self.n)) for name in names}
        self.step_time = np.zeros(self.steps)

    def add(self, name: str, dt: float, agent: int | None = None) -> None:
        self.t[name][self.k, self.agent if agent is None else agent] += dt

    def spread(self, name: str, dt: float) -> None:
        """A batched call for all agents: its time shared equally among them."""
        self.t[name][self.k, :] += dt / self.n


def _timed_with(fn: Callable, on_done: Callable[[float, tuple], None],
                before: Callable[[tuple], None] | None = None, *, overhead: _Overhead):
    """``fn`` timed: ``on_done(seconds, args)`` after each call, the seconds net of the wrappers
    timed inside it (their own cost goes to ``overhead``, for the wrapper around this one)."""
    def wrapper(*args, **kwargs):
        enter = perf()
        if before is not None:
            before(args)
        spent0 = overhead.spent
        t0 = perf()
        try:
            return fn(*args, **kwargs)
        finally:
            t1 = perf()
            inner = overhead.spent - spent0
            on_done(t1 - t0 - inner, args)
            overhead.spent = spent0 + inner + (t0 - enter) + (perf() - t1)

    wrapper.__wrapped__ = fn
    return wrapper


@contextmanager
def instrumented(sim: Simulation, probe: Probe) -> Iterator[Probe]:
    """Wrap ``sim``'s agents, solvers, transport and inner-loop functions with timers (restored after)."""
    _timed = partial(_timed_with, overhead=probe.overhead)  # one account for all the wrappers of this run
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
        cascade = agent._cascade
        if cascade.usable():  # the whole step in one compiled call (control/cascade.py): its own clocks
            def whole(_dt, _a, cascade=cascade, solver=agent.altitude.solver):
                planes, altitude, planar = cascade.last_split  # the call's own clock
                probe.add("avoidance_rows", planes)
                probe.add("compiled_step_altitude", altitude)
                probe.add("compiled_step_planar", planar)
                probe.add("solve", solver.last_c_time)
                probe.add("solve_in_daqp", solver.last_c_time)
                probe.add("daqp_setup_planar", solver.c_call.last_setup_time)  # its last solve: the x-y QP

            cascade.update = _timed(cascade.update, whole)
    world = sim.world  # the simulator's own parts (in "simulator": the rest of the step)
    world.observe = _timed(world.observe, lambda dt, _a: probe.spread("sensing", dt))
    sim._record = _timed(sim._record, lambda dt, _a: probe.spread("recording", dt))
    sim.plant.step = _timed(sim.plant.step, lambda dt, _a: probe.spread("plant", dt))
    tr = sim.transport
    tr.publish = _timed(tr.publish, lambda dt, a: probe.add("messaging", dt, a[0].sender))
    tr.receive = _timed(tr.receive, lambda dt, a: probe.add("messaging", dt, a[0]))
    tr.end_step = _timed(tr.end_step, lambda dt, _a: probe.spread("messaging", dt))
    patches = {
        (simulation_module, "pid_step"): lambda dt, _a: probe.spread("pid", dt),
        (simulation_module, "pid_rk4_substeps"): lambda dt, _a: probe.spread("inner_loop", dt),
        # the one-call agent step as Python calls it: numba's argument conversion and dispatch + its inside
        (cascade_module, "cascade_step"): lambda dt, _a: probe.add("compiled_call", dt),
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
            spent0 = probe.overhead.spent
            t0 = perf()
            sim.step()
            probe.step_time[k] = perf() - t0 - (probe.overhead.spent - spent0)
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
        "daqp_setup_planar": t["daqp_setup_planar"],  # of which: DAQP's set-up of the x-y QP (its own timer)
        "compiled_step_altitude": t["compiled_step_altitude"],  # inside the one-call agent step (cascade.py)
        "compiled_step_planar": t["compiled_step_planar"],
        "compiled_call": t["compiled_call"],  # the whole call, from Python: conversion + dispatch + inside
        "plant": t["plant"],
        "inner_loop": t["inner_loop"],
        "simulator": simulator,
        "sensing": t["sensing"],  # of which (simulator): World.observe
        "recording": t["recording"],  # of which (simulator): Simulation._record
    }
    out = {"unit": "us per agent-step", "controller_total": _stats(total)}
    out.update({name: _stats(v) for name, v in parts.items()})
    if fused:
        out["pid_note"] = "PID fused with the RK4 plant in one compiled call: see of_which.inner_loop"
    out["of_which"] = {name: _stats(v) for name, v in details.items() if np.any(v > 0)}
    return out
