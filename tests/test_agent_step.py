"""The agent's step with DAQP is one compiled call (control/cascade.py) in every case; the
reference step (control/reference_step.py) hands each problem to a solver object instead. With
DAQP behind a solver object (its Python entry point), the two fly the same closed loop: on runs
with obstacles in range, lost and delayed plans, a failed agent, thrust compensation, the
altitude MPC's soft terminal fallback, a row buffer that grows, and the paper formulation's
linearised keep-outs with re-linearisation passes. The solver is chosen the public way (each
MPC's ``solver``), as a user plugging in another solver would."""

from __future__ import annotations

import numpy as np
import pytest

import swarmpc
from swarmpc.bench import truncated
from swarmpc.control import cascade, reference_step
from swarmpc.control.altitude import Fallback
from swarmpc.kernels import mpc_step
from swarmpc.kernels.planes import WINDOW_LAST_STEP
from swarmpc.scenario import load_scenario, parse_scenario
from solvers import through_solver

FIELDS = ("states", "thrust", "virtual", "setpoint", "plans", "reference", "sensed", "plan_steps")
LOG_FIELDS = ("altitude_status", "altitude_fallback", "planar_status", "planar_fallback", "planar_slack",
              "planar_near_slack", "agent_rows", "obstacle_rows")


def _scenario(name: str, steps: int, **changes):
    """A built-in case, truncated, with some of its [planar_mpc], [avoidance] or [altitude_mpc]
    keys changed."""
    data = load_scenario(name).model_dump(mode="json")
    for key, value in changes.items():
        table = next(t for t in ("avoidance", "planar_mpc", "altitude_mpc") if key in data[t])
        data[table][key] = value
    return truncated(parse_scenario(data), steps)


def _run(sc, reference: bool, monkeypatch):
    """The run, and how many agent-steps each step took (and whether the row buffer grew)."""
    taken = {"compiled": 0, "reference": 0, "grown": 0}
    real_compiled, real_reference = cascade.Cascade.update, reference_step.ReferenceStep.update
    fit = mpc_step.PlanarStep._fit

    def counted(kind, real):
        def update(self, *args):
            taken[kind] += 1
            return real(self, *args)
        return update

    def grown(self, rows):
        taken["grown"] += rows > 0
        return fit(self, rows)

    with monkeypatch.context() as m:
        m.setattr(cascade.Cascade, "update", counted("compiled", real_compiled))
        m.setattr(reference_step.ReferenceStep, "update", counted("reference", real_reference))
        m.setattr(mpc_step.PlanarStep, "_fit", grown)
        sim = swarmpc.Simulation(sc, integrator="rk4")
        solvers = []
        if reference:
            solvers = [through_solver(agent) for agent in sim.agents]
        result = sim.run()
    return result, taken, solvers


def _same_run(fast, slow) -> None:
    for field in FIELDS:
        np.testing.assert_array_equal(getattr(fast, field), getattr(slow, field), err_msg=field)
    for field in LOG_FIELDS:
        np.testing.assert_array_equal(getattr(fast.solver, field), getattr(slow.solver, field), err_msg=field)


@pytest.mark.parametrize("name,steps,changes,exercises", [
    ("case1", 300, {}, "grown"),  # the row buffer grows inside the compiled step
    ("case1", 200, {"thrust_compensation": True}, "grown"),
    ("case1", 150, {"terminal_constraints": True}, "soft"),  # (10g-h) infeasible early in the climb
    ("case2", 300, {}, "obstacles"),  # the obstacles come into range: their planes and braking rows
    ("case2", 300, {"braking_rows": False}, "obstacles"),
    ("case2", 300, {"formulation": "paper"}, "obstacles"),  # keep-outs, re-linearised
    ("moving_obstacle", 300, {}, "obstacles"),
    ("lossy_comms", 300, {}, "unheard"),  # neighbours sensed but unheard, no plan pair yet
    ("lossy_comms", 300, {"formulation": "paper"}, "lossy"),
    ("agent_failure", 300, {}, "failed"),
])
def test_the_compiled_step_flies_the_reference_steps_closed_loop(name, steps, changes, exercises, monkeypatch):
    sc = _scenario(name, steps, **changes)
    fast, taken, _ = _run(sc, False, monkeypatch)
    slow, untaken, solvers = _run(sc, True, monkeypatch)
    agent_steps = fast.thrust.size  # (steps, agents)
    assert taken["compiled"] == agent_steps and taken["reference"] == 0  # every step compiled
    assert untaken["reference"] == agent_steps and untaken["compiled"] == 0
    assert all(s.calls >= 2 * steps for s in solvers)  # both MPCs went through solve()
    log = fast.solver
    if exercises == "grown":
        assert taken["grown"] > 0
    elif exercises == "soft":
        assert np.any(log.altitude_fallback == list(Fallback).index(Fallback.SOFT))
    elif exercises == "obstacles":
        assert log.obstacle_rows.max() > 0 and log.agent_rows.max() > 0
    elif exercises == "unheard":
        planes_per_plan = sc.planar_mpc.prediction_horizon - 1  # (a sensed vehicle's rows: Hp)
        assert np.any(log.agent_rows % planes_per_plan != 0)
    _same_run(fast, slow)


def test_a_grid_swarm_with_pruned_links_flies_the_reference_steps_closed_loop(monkeypatch):
    """30 agents 1 m apart with 3 m links (the bench's grid): ~23 neighbours each, some sensed but
    unheard, and a DAQP workspace the compiled step sizes for every sensed neighbour's planes."""
    from swarmpc.bench import grid_scenario

    sc = grid_scenario(30, 40, comm_range=3.0)
    fast, _, _ = _run(sc, False, monkeypatch)
    slow, _, _ = _run(sc, True, monkeypatch)
    assert fast.solver.agent_rows.max() > 0
    for field in FIELDS:
        np.testing.assert_array_equal(getattr(fast, field), getattr(slow, field), err_msg=field)


def test_a_warm_slot_keeps_its_multipliers_when_it_grows():
    """Growing a warm-start slot (a caller asked for a larger workspace) keeps what the next solve
    starts from: the multipliers by row and by key, and which keys the last solve had."""
    from swarmpc.kernels.daqp_c import WarmSlot

    slot = WarmSlot()
    slot.lam[:5], slot.keyed[:7], slot.prev[:3], slot.info[:] = np.arange(5) + 1.0, np.arange(7) + 2.0, [1, 2, 3], \
        [1, 8, 7, 3]
    before = (slot.lam[:16].copy(), slot.keyed[:16].copy(), slot.prev[:16].copy(), slot.info.copy())
    slot.fit(100, 500)
    assert slot.lam.shape[0] >= 100 and slot.keyed.shape[0] >= 500
    for got, want in zip((slot.lam, slot.keyed, slot.prev, slot.info), before):
        np.testing.assert_array_equal(got[:want.shape[0]], want)
    assert not slot.lam[16:].any() and not slot.keyed[16:].any()


def test_an_unheard_neighbour_in_range_gets_tangent_planes_in_both_steps():
    """A neighbour in sensing range whose plan did not arrive: both steps add its tangent planes
    (``avoidance.sensed_planes``) after the one plan's separating planes, count its rows, and
    give the same command (to rounding: the solver object starts this solve cold, the compiled
    step warm from the previous one)."""
    sc = _scenario("case1", 5)
    commands = []
    for reference in (False, True):
        sim = swarmpc.Simulation(sc, integrator="rk4")
        sim.step()
        agent = sim.agents[0]
        if reference:
            through_solver(agent)
        obs = sim.world.observe(sim.k, sim.time, sim.states,
                                swarmpc.dynamics.rigid_body.inertial_velocities(sim.states),
                                sc.avoidance.detection_range)[0][0]
        inbox = dict(sim.transport.receive(0))
        assert len(obs.neighbours) == 2 and len(inbox) == 2
        del inbox[int(obs.neighbours.agents[0])]  # a neighbour in range whose plan did not arrive
        commands.append(agent.update(obs, inbox))
    fast, slow = commands
    # one neighbour's planes (its newest pair's, and the near rows of each older pair of the plan
    # window, h = 2..WINDOW_LAST_STEP), one sensed
    older = sum(bin(w).count("1") - 1 for w in getattr(fast.plan_steps, "window", {}).values())
    near = WINDOW_LAST_STEP - 1
    assert fast.n_agent_rows == slow.n_agent_rows == (agent.hp - 1) + older * near + agent.hp
    assert fast.plan_steps == slow.plan_steps and len(fast.plan_steps) == 1
    for name in ("thrust", "virtual", "setpoint", "plan"):
        np.testing.assert_allclose(getattr(fast, name), getattr(slow, name), rtol=1e-9, atol=1e-12, err_msg=name)
    for mpc in ("altitude", "planar"):
        for name in ("u", "moves", "positions", "velocities", "slack"):
            np.testing.assert_allclose(getattr(getattr(fast, mpc), name), getattr(getattr(slow, mpc), name),
                                       rtol=1e-9, atol=1e-12, err_msg=f"{mpc}.{name}")
        assert getattr(fast, mpc).status is getattr(slow, mpc).status


def test_one_compiled_step_serves_every_case():
    """The compiled step is compiled once for every case it meets (numba compiles a function once
    per type of its arguments: a case that passed other array types would compile it again, tens
    of seconds on a first run)."""
    from swarmpc.kernels.cascade import cascade_step

    for name, changes in (("case1", {}), ("agent_failure", {}), ("lossy_comms", {}),
                          ("case2", {"formulation": "paper"}), ("moving_obstacle", {})):
        swarmpc.Simulation(_scenario(name, 60, **changes), integrator="rk4").run()
    assert len(cascade_step.signatures) == 1
