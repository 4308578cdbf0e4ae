"""The public controller API: a loop of one's own (Controller, Observation, InProcessTransport,
a plant, Recorder) flies a scenario as swarmpc's Simulation does, and the contract cannot be
broken by omission."""

from __future__ import annotations

import numpy as np
import pytest

import swarmpc
from swarmpc.dynamics.state import POS, STATE_DIM

from independent import closest_pair_per_step


def _short(name: str, duration: float, **tables) -> swarmpc.Scenario:
    from swarmpc.scenario import parse_scenario

    data = swarmpc.load_scenario(name).model_dump(mode="json")
    data["duration"] = duration
    data["simulation"]["integrator"] = "rk4"
    data.update(tables)
    return parse_scenario(data, "test")


def _starts(sc) -> np.ndarray:
    states = np.zeros((len(sc.agents), STATE_DIM))
    states[:, POS] = [a.start for a in sc.agents]
    return states


def fly_outside(sc: swarmpc.Scenario) -> swarmpc.SimulationResult:
    """The README's loop: public names only, swarmpc's RK4 plant stepped interval by interval."""
    n = len(sc.agents)
    transport = swarmpc.InProcessTransport(n)
    ctrls = [swarmpc.Controller(sc, i, transport) for i in range(n)]
    states = _starts(sc)
    for c, s in zip(ctrls, states):
        c.start(s)
    transport.end_step()
    world, recorder = swarmpc.World(sc), swarmpc.Recorder(sc)
    plant = swarmpc.RK4Plant(swarmpc.vehicle_of(sc))
    for k in range(sc.steps + 1):
        observations, sensed = world.observations(k, states)
        commands = [c.step(o) for c, o in zip(ctrls, observations)]
        transport.end_step()
        recorder.record(k, states, commands, sensed)
        if k == sc.steps:
            break
        thrust = np.array([cmd.thrust for cmd in commands])
        for _ in range(ctrls[0].rate_multiple):
            torque = np.array([c.torque(s, c.inner_dt) for c, s in zip(ctrls, states)])
            states = plant.step(states, swarmpc.PlantInputs(thrust, torque), ctrls[0].inner_dt)
    return recorder.result()


@pytest.fixture(scope="module")
def case2_both():
    sc = _short("case2", 6.0)
    return fly_outside(sc), swarmpc.Simulation(sc).run()


def test_own_loop_flies_case2_as_the_simulation_does(case2_both):
    mine, theirs = case2_both
    assert mine.states.shape == theirs.states.shape
    np.testing.assert_allclose(mine.states, theirs.states, rtol=0, atol=1e-6)  # summation order differs
    np.testing.assert_allclose(mine.plans, theirs.plans, rtol=0, atol=1e-6)
    assert np.array_equal(mine.sensed, theirs.sensed) and mine.sensed.any()  # the obstacle is sensed
    for key in ("min_separation", "min_obstacle_clearance"):
        assert mine.metrics[key] == pytest.approx(theirs.metrics[key], abs=1e-6)


def test_recorder_writes_a_run_folder_that_loads_back(case2_both, tmp_path):
    mine, _ = case2_both
    out = mine.save(tmp_path / "run")
    again = swarmpc.SimulationResult.load(out)
    np.testing.assert_allclose(again.states, mine.states, rtol=1e-8, atol=1e-8)
    assert again.metrics["guarantee"] == mine.metrics["guarantee"]
    pos = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)[:, 3:6].reshape(mine.t.size, -1, 3)
    assert closest_pair_per_step(pos).min() >= 2 * mine.scenario.vehicle.radius


def test_recorder_refuses_steps_out_of_order():
    sc = _short("case1", 0.1)
    rec = swarmpc.Recorder(sc)
    with pytest.raises(ValueError, match="out of order"):
        rec.record(1, _starts(sc), [])


# -- the contract -------------------------------------------------------------------------------
@pytest.fixture()
def pair():
    sc = _short("case1", 1.0)
    transport = swarmpc.InProcessTransport(3)
    return sc, transport, [swarmpc.Controller(sc, i, transport) for i in range(3)]


def test_step_before_start_is_refused(pair):
    sc, _, ctrls = pair
    obs = swarmpc.Observation.from_state(0, 0.0, _starts(sc)[0])
    with pytest.raises(swarmpc.ContractError, match="before start"):
        ctrls[0].step(obs)


def test_start_twice_is_refused(pair):
    sc, _, ctrls = pair
    ctrls[0].start(_starts(sc)[0])
    with pytest.raises(swarmpc.ContractError, match="twice"):
        ctrls[0].start(_starts(sc)[0])


def test_steps_out_of_order_are_refused(pair):
    sc, transport, ctrls = pair
    states = _starts(sc)
    for c, s in zip(ctrls, states):
        c.start(s)
    transport.end_step()
    with pytest.raises(swarmpc.ContractError, match="expected step 0"):
        ctrls[0].step(swarmpc.Observation.from_state(1, 0.02, states[0]))
    ctrls[0].step(swarmpc.Observation.from_state(0, 0.0, states[0]))
    with pytest.raises(swarmpc.ContractError, match="expected step 1"):
        ctrls[0].step(swarmpc.Observation.from_state(0, 0.0, states[0]))


def test_wrong_state_shape_is_refused(pair):
    sc, _, ctrls = pair
    with pytest.raises(ValueError, match=r"shape \(12,\)"):
        ctrls[0].start(np.zeros(9))
    with pytest.raises(ValueError, match=r"shape \(12,\)"):
        swarmpc.Observation.from_state(0, 0.0, np.zeros((3, 12)))
    with pytest.raises(ValueError, match="finite"):
        swarmpc.Observation.from_state(0, 0.0, np.full(12, np.nan))


def test_torque_checks_dt_and_count(pair):
    sc, transport, ctrls = pair
    states = _starts(sc)
    with pytest.raises(swarmpc.ContractError, match="before the first step"):
        ctrls[0].torque(states[0], ctrls[0].inner_dt)
    for c, s in zip(ctrls, states):
        c.start(s)
    transport.end_step()
    ctrls[0].step(swarmpc.Observation.from_state(0, 0.0, states[0]))
    with pytest.raises(ValueError, match="Ts / rate_multiple"):
        ctrls[0].torque(states[0], sc.dt)
    for _ in range(sc.attitude.rate_multiple):
        assert ctrls[0].torque(states[0], ctrls[0].inner_dt).shape == (3,)
    with pytest.raises(swarmpc.ContractError, match="more than rate_multiple"):
        ctrls[0].torque(states[0], ctrls[0].inner_dt)


def test_start_announces_the_plan_that_gives_step_0_its_avoidance_rows(pair):
    sc, transport, ctrls = pair
    states = _starts(sc)
    for c, s in zip(ctrls, states):
        c.start(s)
    transport.end_step()
    assert set(transport.receive(0)) == {1, 2}
    cmd = ctrls[0].step(swarmpc.Observation.from_state(0, 0.0, states[0]))
    assert cmd.n_agent_rows > 0 or set(cmd.plan_steps) == {1, 2}


def test_reference_can_change_while_running():
    sc = _short("hover", 2.0)
    transport = swarmpc.InProcessTransport(1)
    ctrl = swarmpc.Controller.from_parts({"type": "hover", "position": [0.0, 0.0, -2.0]}, transport)
    state = np.zeros(STATE_DIM)
    ctrl.start(state)
    transport.end_step()
    first = ctrl.step(swarmpc.Observation.from_state(0, 0.0, state))
    transport.end_step()
    ctrl.set_reference({"type": "hover", "position": [0.0, 5.0, -2.0]})
    second = ctrl.step(swarmpc.Observation.from_state(1, sc.dt, state))
    assert np.allclose(first.reference, [0, 0, -2]) and np.allclose(second.reference, [0, 5, -2])
    assert second.setpoint[0] < 0 or second.virtual[1] < 0 or second.plan[-1, 1] > first.plan[-1, 1]


# -- frames -------------------------------------------------------------------------------------
def _random_state(rng) -> np.ndarray:
    s = np.zeros(STATE_DIM)
    s[:3] = rng.normal(size=3)
    s[3:6] = rng.uniform(-0.6, 0.6, 3) * np.array([1.0, 1.0, 4.0])
    s[6:] = rng.normal(size=6)
    return s


def test_zup_quaternion_observation_is_the_ned_state():
    """A state described as a z-up/FLU simulator would (position, world velocity, quaternion,
    FLU rates: each converted with D = diag(1, -1, -1), the rotation as D R D) comes back as the
    same NED 12-state."""
    from swarmpc.dynamics.rigid_body import inertial_velocities, rotation_matrix
    from swarmpc.observation import quaternion_from_rotation

    rng = np.random.default_rng(3)
    d = np.diag([1.0, -1.0, -1.0])
    for _ in range(20):
        s = _random_state(rng)
        rot = rotation_matrix(*s[3:6])
        v_world = inertial_velocities(s[None])[0]
        obs = swarmpc.Observation.from_zup(0, 0.0, d @ s[:3], d @ v_world,
                                           quaternion=quaternion_from_rotation(d @ rot @ d), body_rates=d @ s[9:])
        np.testing.assert_allclose(obs.state, s, atol=1e-12)
        np.testing.assert_allclose(obs.velocity, v_world, atol=1e-12)
        ned = swarmpc.Observation.from_ned(0, 0.0, s[:3], s[6:9], euler=s[3:6], body_rates=s[9:],
                                           velocity_frame="body")
        np.testing.assert_allclose(ned.state, s, atol=1e-12)


def test_zup_command_is_the_ned_setpoint_seen_from_above(case2_both):
    from swarmpc.dynamics.rigid_body import rotation_matrix
    from swarmpc.observation import rotation_from_quaternion

    d = np.diag([1.0, -1.0, -1.0])
    sc = _short("case1", 0.1)
    transport = swarmpc.InProcessTransport(3)
    ctrls = [swarmpc.Controller(sc, i, transport) for i in range(3)]
    states = _starts(sc)
    for c, s in zip(ctrls, states):
        c.start(s)
    transport.end_step()
    cmd = ctrls[0].step(swarmpc.Observation.from_state(0, 0.0, states[0]))
    thrust, q = cmd.to_zup()
    assert thrust == cmd.thrust == cmd.attitude[0]
    np.testing.assert_allclose(rotation_from_quaternion(q), d @ rotation_matrix(*cmd.setpoint) @ d, atol=1e-12)


def test_observation_refuses_two_attitudes_or_none():
    with pytest.raises(ValueError, match="exactly one"):
        swarmpc.Observation.from_ned(0, 0.0, np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="exactly one"):
        swarmpc.Observation.from_ned(0, 0.0, np.zeros(3), np.zeros(3), euler=np.zeros(3),
                                     quaternion=[0, 0, 0, 1])


def test_with_sensing_keeps_the_measurement_and_replaces_the_reports():
    sc = _short("case2", 0.1)
    world = swarmpc.World(sc)
    states = _starts(sc)
    states[0, :3] = sc.obstacles[0].center  # agent 0 right at the obstacle: it senses it
    states[0, 0] -= 1.0
    sensed = world.observations(0, states)[0][0]
    own = swarmpc.Observation.from_state(0, 0.0, states[0])
    both = own.with_sensing(sensed.obstacles, sensed.neighbours)
    assert len(both.obstacles) == 1 and np.array_equal(both.state, own.state)
    assert len(both.neighbours) == len(sensed.neighbours)
