"""The agent's step in one compiled call (control/cascade.py) gives the same closed loop, bit for
bit, as the Python path through the same kernels, on runs that take it most of the time and
leave it where they must: obstacles in range, lost and delayed plans (planes from older plan
pairs, neighbours heard by none but the sensor), a failed agent, thrust compensation."""

from __future__ import annotations

import numpy as np
import pytest

import swarmpc
from swarmpc.bench import truncated
from swarmpc.control import cascade
from swarmpc.kernels import mpc_step as compiled_mpc
from swarmpc.kernels.planes import WINDOW_LAST_STEP
from swarmpc.scenario import load_scenario, parse_scenario

FIELDS = ("states", "thrust", "virtual", "setpoint", "plans", "reference", "sensed", "plan_steps")


def _scenario(name: str, steps: int, **changes):
    """A built-in case, truncated, with some of its [planar_mpc] or [avoidance] keys changed."""
    data = load_scenario(name).model_dump(mode="json")
    for key, value in changes.items():
        data["avoidance" if key in data["avoidance"] else "planar_mpc"][key] = value
    return truncated(parse_scenario(data), steps)


def _run(sc, compiled: bool, monkeypatch):
    taken = {"compiled": 0, "python": 0, "grown": 0}
    real, fit = cascade.Cascade.update, compiled_mpc.PlanarStep._fit

    def counted(self, *args):
        out = real(self, *args)
        taken["compiled" if out is not None else "python"] += 1
        return out

    def grown(self, rows):  # the x-y row buffer made larger (in the compiled step: inside the call)
        taken["grown"] += rows > 0
        return fit(self, rows)

    with monkeypatch.context() as m:
        m.setattr(cascade.Cascade, "update", counted)
        m.setattr(compiled_mpc.PlanarStep, "_fit", grown)
        sim = swarmpc.Simulation(sc, integrator="rk4")
        for agent in sim.agents:
            assert agent._cascade is not None
            if not compiled:
                agent._cascade = None
        return sim.run(), taken


@pytest.mark.parametrize("name,steps,planar,share,also", [
    ("case1", 300, {}, 1.0, "grown"),  # the row buffer grows inside the compiled step
    ("case1", 200, {"thrust_compensation": True}, 1.0, "grown"),
    ("case2", 300, {}, 1.0, "obstacles"),  # the obstacles come into range: their planes and braking rows
    ("case2", 300, {"braking_rows": False}, 1.0, "obstacles"),
    ("moving_obstacle", 300, {}, 1.0, "obstacles"),
    ("lossy_comms", 300, {}, 0.9, "python"),  # neighbours sensed but unheard: compiled too; no plan yet: Python
    ("agent_failure", 300, {}, 0.3, "python"),  # a failed agent: the Python path
])
def test_compiled_agent_step_is_the_python_path_bit_for_bit(name, steps, planar, share, also, monkeypatch):
    sc = _scenario(name, steps, **planar)
    fast, taken = _run(sc, True, monkeypatch)
    slow, untaken = _run(sc, False, monkeypatch)
    total = taken["compiled"] + taken["python"]
    assert taken["compiled"] >= share * total > 0 and untaken["compiled"] == 0  # it was taken (and not)
    if also == "python":
        assert taken["python"] > 0  # and left where it must be
    elif also == "grown":
        assert taken["grown"] > 0  # the row buffer grew inside the compiled step, and the run is still the same
    else:
        assert taken["python"] == 0 and fast.solver.obstacle_rows.max() > 0
    for field in FIELDS:
        np.testing.assert_array_equal(getattr(fast, field), getattr(slow, field), err_msg=field)
    for field in ("altitude_status", "altitude_fallback", "planar_status", "planar_fallback", "planar_slack",
                  "planar_near_slack", "agent_rows", "obstacle_rows"):
        np.testing.assert_array_equal(getattr(fast.solver, field), getattr(slow.solver, field), err_msg=field)


def test_a_grid_swarm_with_pruned_links_is_the_python_path_bit_for_bit(monkeypatch):
    """30 agents 1 m apart with 3 m links (the bench's grid): ~23 neighbours each, some sensed but
    unheard, and a DAQP workspace the compiled step sizes for every sensed neighbour's planes
    (larger than the Python path's): the same run, bit for bit."""
    from swarmpc.bench import grid_scenario

    sc = grid_scenario(30, 40, comm_range=3.0)
    fast, taken = _run(sc, True, monkeypatch)
    slow, _ = _run(sc, False, monkeypatch)
    assert taken["python"] == 0 and fast.solver.agent_rows.max() > 0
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


def test_an_unheard_neighbour_in_range_gets_the_python_paths_sensed_planes():
    """A neighbour in sensing range whose plan did not arrive: the compiled step adds its tangent
    planes (``avoidance.sensed_planes``) after the separating planes, as the Python path does; the
    same step through each gives the same command, bit for bit, and both count its rows."""
    sc = _scenario("case1", 5)
    commands = []
    for compiled in (True, False):
        sim = swarmpc.Simulation(sc, integrator="rk4")
        sim.step()
        agent = sim.agents[0]
        if not compiled:
            agent._cascade = None
        obs = sim.world.observe(sim.k, sim.time, sim.states,
                                swarmpc.dynamics.rigid_body.inertial_velocities(sim.states),
                                sc.avoidance.detection_range)[0][0]
        inbox = dict(sim.transport.receive(0))
        assert len(obs.neighbours) == 2 and len(inbox) == 2
        del inbox[int(obs.neighbours.agents[0])]  # a neighbour in range whose plan did not arrive
        commands.append(agent.update(obs, inbox))
        assert compiled is (agent._cascade is not None and agent._cascade.taken)
    fast, slow = commands
    # one neighbour's planes (its newest pair's, and the near rows of each older pair of the plan
    # window, h = 2..WINDOW_LAST_STEP), one sensed
    older = sum(bin(w).count("1") - 1 for w in getattr(fast.plan_steps, "window", {}).values())
    near = WINDOW_LAST_STEP - 1
    assert fast.n_agent_rows == slow.n_agent_rows == (agent.hp - 1) + older * near + agent.hp
    assert fast.plan_steps == slow.plan_steps and len(fast.plan_steps) == 1
    for name in ("thrust", "virtual", "setpoint", "plan"):
        assert np.array_equal(getattr(fast, name), getattr(slow, name)), name
    for mpc in ("altitude", "planar"):
        for name in ("u", "moves", "positions", "velocities", "status", "fallback", "iterations", "slack"):
            assert np.array_equal(getattr(getattr(fast, mpc), name), getattr(getattr(slow, mpc), name)), (mpc, name)
