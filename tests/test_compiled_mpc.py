"""The MPCs' compiled step (build + DAQP + plan in one call, control/compiled_mpc.py) gives the same
closed loop, bit for bit, as the generic path (build a QuadraticProgram, hand it to the solver,
compute the plan), on runs that exercise every branch: the altitude MPC's soft terminal fallback,
separating planes, obstacle and sensed-agent planes, and the paper formulation's linearised
keep-outs with re-linearisation passes."""

from __future__ import annotations

import numpy as np
import pytest

import swarmpc
from swarmpc.bench import truncated
from swarmpc.control.altitude import Fallback
from swarmpc.coordination.constraints import KeepOuts
from swarmpc.scenario import load_scenario, parse_scenario


class GenericPath:
    """Delegates to a real solver; not DAQP's C path itself, so the MPCs take their generic path."""

    def __init__(self, inner) -> None:
        self.inner, self.name, self.calls = inner, inner.name, 0

    def solve(self, qp, x0=None):
        self.calls += 1
        return self.inner.solve(qp, x0)


def _scenario(name: str, formulation: str, steps: int):
    data = load_scenario(name).model_dump(mode="json")
    data.setdefault("avoidance", {})["formulation"] = formulation
    data["altitude_mpc"]["terminal_constraints"] = True  # (10g-h): infeasible in the first steps of the climb
    if name == "case2":  # the obstacle next to the start: obstacle planes or keep-outs early
        data["obstacles"] = [{"center": [3.6, 2.4, -1.0], "radius": 1.0}]
    return truncated(parse_scenario(data), steps)


def _run(sc, generic: bool):
    sim = swarmpc.Simulation(sc, integrator="rk4")
    wrappers = []
    for agent in sim.agents:
        assert agent.planar._compiled is not None and agent.altitude._compiled is not None
        if generic:
            w = GenericPath(agent.planar.solver)
            agent.altitude.solver = agent.planar.solver = w
            assert agent.planar._compiled is None and agent.altitude._compiled is None
            wrappers.append(w)
    return sim.run(), wrappers


@pytest.mark.parametrize("name,formulation", [("case1", "safe"), ("case2", "safe"), ("case2", "paper")])
def test_compiled_step_is_the_generic_path_bit_for_bit(name, formulation):
    sc = _scenario(name, formulation, 150)
    fast, _ = _run(sc, generic=False)
    slow, wrappers = _run(sc, generic=True)
    assert all(w.calls >= 2 * 150 for w in wrappers)  # the generic runs did go through solve()
    for field in ("states", "thrust", "virtual", "setpoint", "plans", "sensed", "plan_steps"):
        np.testing.assert_array_equal(getattr(fast, field), getattr(slow, field), err_msg=field)
    log_f, log_s = fast.solver, slow.solver
    for field in ("altitude_status", "altitude_fallback", "planar_status", "planar_fallback", "planar_slack",
                  "planar_near_slack", "agent_rows", "obstacle_rows"):
        np.testing.assert_array_equal(getattr(log_f, field), getattr(log_s, field), err_msg=field)
    assert np.any(log_f.altitude_fallback == list(Fallback).index(Fallback.SOFT))  # terminal rows infeasible
    if name == "case2":
        assert log_f.obstacle_rows.max() > 0 and log_f.agent_rows.max() > 0


def test_compiled_step_makes_room_for_many_kept_rows():
    """The compiled step keeps a row buffer for the rows the presolve keeps (64 at first); a
    problem that keeps more makes it grow and is solved as the generic path solves it."""
    from swarmpc.control.planar import PlanarMPC
    from swarmpc.control.qp import DAQPSolver
    from swarmpc.coordination.constraints import HalfSpaces, Kind
    from swarmpc.dynamics.vehicle import TABLE_I

    sc = load_scenario("case1")
    hp = sc.planar_mpc.prediction_horizon
    fast, slow = (PlanarMPC(sc.planar_mpc, sc.avoidance, sc.dt, TABLE_I, DAQPSolver(warm_start=False))
                  for _ in range(2))
    slow.solver = GenericPath(slow.solver)
    rng = np.random.default_rng(3)
    m = 300
    normal = rng.normal(size=(m, 3))
    normal[:, 2] = 0.0
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    hs = HalfSpaces(rng.integers(2, hp + 1, size=m), normal, rng.uniform(-0.3, 0.05, size=m), np.full(m, Kind.AGENT))
    args = (np.zeros(2), np.zeros(2), 9.81 * TABLE_I.mass, np.zeros(2), np.zeros((hp, 2)), np.zeros((hp, 2)),
            np.full(hp, -2.0), KeepOuts.empty(), hs, np.zeros((hp, 3)))
    a, b = fast.update(*args), slow.update(*args)
    assert fast._compiled.rows > 64  # it grew
    np.testing.assert_array_equal(a.moves, b.moves)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert a.status is b.status
