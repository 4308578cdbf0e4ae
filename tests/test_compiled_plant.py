"""The compiled plant: kernels equal the NumPy references, and the rk4 closed loop equals rk45.

References: :func:`swarm_derivative` (NumPy, eqs. 1-3), :func:`step_rk4_numpy` (NumPy RK4),
solve_ivp RK45 (rtol 1e-8), and :class:`AttitudePID` in pure Python (the uncompiled source of
eq. 19). Closed loop: Case 1 and Case 2 with ``integrator = "rk4"`` against the default rk45.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc import Simulation, load_scenario
from swarmpc.control.attitude import AttitudePID, pid_torques, pid_torques_compiled
from swarmpc.dynamics import TABLE_I, Vehicle, swarm_derivative
from swarmpc.kernels.plant import derivative, plant_arrays, rk4
from swarmpc.dynamics.integrators import Integrator, PlantInputs, plant_step, step_rk4_numpy
from swarmpc.dynamics.rigid_body import euler_rates
from swarmpc.dynamics.state import ANG
from swarmpc.kernels.inner_loop import pid_rk4_substeps, pid_step
from swarmpc.metrics import PAPER_TABLE_V, min_separation_per_step, obstacle_clearance_per_step
from test_dynamics import random_states as dynamics_random_states


def random_states(rng: np.random.Generator, n: int, max_angle: float = 1.2) -> np.ndarray:
    return dynamics_random_states(rng, n, max_angle, position=10.0, velocity=4.0, rate=3.0)


@pytest.mark.parametrize("seed", range(5))
def test_compiled_derivative_equals_numpy(seed):
    rng = np.random.default_rng(seed)
    n = 1 + 7 * seed
    states = random_states(rng, n)
    thrust = rng.uniform(0, 20, n)
    torque = rng.uniform(-2, 2, (n, 3))
    veh = Vehicle(mass=rng.uniform(0.5, 2), inertia=tuple(rng.uniform(5e-3, 2e-2, 3)), drag=0.3 * seed)
    ref = swarm_derivative(states, thrust, torque, veh)
    np.testing.assert_allclose(derivative(states, thrust, torque, veh), ref, rtol=1e-13, atol=1e-12)
    wind = rng.uniform(-5, 5, (n, 3))  # drag acts only with wind (and drag > 0)
    ref = swarm_derivative(states, thrust, torque, veh, wind=wind)
    np.testing.assert_allclose(derivative(states, thrust, torque, veh, wind), ref, rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize("n", [1, 3, 100])
def test_compiled_rk4_equals_numpy_rk4_and_rk45(n):
    rng = np.random.default_rng(n)
    states = random_states(rng, n, max_angle=0.5)
    inputs = PlantInputs(rng.uniform(5, 15, n), rng.uniform(-0.05, 0.05, (n, 3)))
    fast = plant_step(states, inputs, 0.004, TABLE_I, Integrator.RK4)
    np.testing.assert_allclose(fast, step_rk4_numpy(states, inputs, 0.004, TABLE_I), rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(fast, plant_step(states, inputs, 0.004, TABLE_I, Integrator.RK45), atol=1e-9)
    assert np.array_equal(rk4(states, inputs.thrust, inputs.torque, 0.0, TABLE_I), states)
    assert not np.shares_memory(fast, states)


def test_pid_compiled_equals_python_and_agent_pid():
    """Both compilations of eq. (19) agree exactly, including yaw wrapping and both clamps."""
    from swarmpc.scenario import load_scenario as load

    cfg = load("case1").attitude
    rng = np.random.default_rng(3)
    n, dt = 40, 0.004
    angles = rng.uniform(-4, 4, (n, 3))  # yaw errors beyond ±pi get wrapped
    rates = rng.uniform(-5, 5, (n, 3))
    setpoints = rng.uniform(-4, 4, (n, 3))
    gains = [np.tile(np.asarray(g, dtype=float), (n, 1)) for g in (cfg.kp, cfg.ki, cfg.kd)]
    i_py = rng.uniform(-0.6, 0.6, (n, 3))
    i_nb = i_py.copy()
    pids = [AttitudePID(cfg, dt) for _ in range(n)]
    for pid, row in zip(pids, i_py):
        pid.integral[:] = row
    for _ in range(20):
        t_py = pid_torques(angles, rates, setpoints, i_py, *gains, dt, cfg.integral_limit, cfg.torque_limit)
        t_nb = pid_torques_compiled(angles, rates, setpoints, i_nb, *gains, dt, cfg.integral_limit, cfg.torque_limit)
        t_ag = np.array([p.update(angles[i], rates[i], setpoints[i]) for i, p in enumerate(pids)])
        np.testing.assert_allclose(t_nb, t_py, rtol=0, atol=1e-15)
        np.testing.assert_allclose(t_ag, t_py, rtol=0, atol=1e-15)
        np.testing.assert_allclose(i_nb, i_py, rtol=0, atol=1e-15)
        np.testing.assert_allclose(np.array([p.integral for p in pids]), i_py, rtol=0, atol=1e-15)
    assert np.abs(t_py).max() == pytest.approx(cfg.torque_limit)  # the torque clamp was exercised
    assert np.abs(i_py).max() == pytest.approx(cfg.integral_limit)  # and the anti-windup clamp
    yaw_err = setpoints[:, 2] - angles[:, 2]
    assert np.any(np.abs(yaw_err) > np.pi)


def test_fused_inner_loop_equals_python_loop():
    """pid_rk4_substeps (one compiled call) = per-agent AttitudePID + NumPy RK4, sub-step by sub-step."""
    cfg = load_scenario("case1").attitude
    rng = np.random.default_rng(4)
    n, sub, dt = 6, cfg.rate_multiple, 0.02 / cfg.rate_multiple
    states = random_states(rng, n, max_angle=0.3)
    thrust = rng.uniform(8, 12, n)
    setpoints = rng.uniform(-0.2, 0.2, (n, 3))
    pids = [AttitudePID(cfg, dt) for _ in range(n)]
    gains = [np.array([getattr(p, g) for p in pids]) for g in ("kp", "ki", "kd")]
    lim = (cfg.integral_limit, cfg.torque_limit)
    ref = states.copy()
    fast, integral = states.copy(), np.zeros((n, 3))
    rk45_states, rk45_integral = states.copy(), np.zeros((n, 3))
    for _ in range(4):  # four control steps
        for _ in range(sub):
            torque = np.array([p.update(ref[i, ANG], euler_rates(ref[i : i + 1])[0], setpoints[i])
                               for i, p in enumerate(pids)])
            ref = step_rk4_numpy(ref, PlantInputs(thrust, torque), dt, TABLE_I)
            torque45 = pid_step(rk45_states, setpoints, rk45_integral, *gains, dt, *lim)
            rk45_states = np.ascontiguousarray(
                plant_step(rk45_states, PlantInputs(thrust, torque45), dt, TABLE_I, Integrator.RK45))
        pid_rk4_substeps(fast, thrust, setpoints, integral, *gains, dt, *lim, sub, *plant_arrays(TABLE_I),
                         np.zeros((0, 3)), False)
    np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(integral, np.array([p.integral for p in pids]), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(rk45_states, ref, atol=1e-6)  # RK4 vs RK45 (rtol 1e-8) over 80 ms
    assert np.max(np.abs(fast - states)) > 0.01  # it moved


# -- closed loop: rk4 against rk45 -------------------------------------------------------------
# Tolerance on the Table V figures (MSE per axis, mean distance per agent): 2 % relative.
# One 4 ms RK4 step is ~1e-9 m from RK45 (rtol 1e-8), but the closed loop amplifies such noise
# through discrete events (moves at their bound in ~99 % of solves, active slack rows, active
# set switches): measured differences are 0.3 % (Case 2, mean distance of agent 2) and 0.02 %
# (Case 1). 2 % keeps ~7x headroom over that and is 5x tighter than the Table V band of the
# closed-loop tests; min separation must agree to 5 mm and both runs must stay safe.
RELATIVE = 0.02
SEPARATION_ABS = 0.005


@pytest.fixture(scope="module", params=["case2", "case1"])
def both(request):
    sc = load_scenario(request.param)
    return request.param, {integ: Simulation(sc, integrator=integ).run() for integ in ("rk45", "rk4")}


@pytest.mark.slow
def test_rk4_matches_rk45_on_table_v(both):
    name, runs = both
    a, b = runs["rk45"], runs["rk4"]
    for axis in "xyz":
        assert b.metrics["mse"][axis] == pytest.approx(a.metrics["mse"][axis], rel=RELATIVE), axis
    for i, (da, db) in enumerate(zip(a.metrics["mean_distance"], b.metrics["mean_distance"])):
        assert db == pytest.approx(da, rel=RELATIVE), i
    assert b.metrics["min_separation"] == pytest.approx(a.metrics["min_separation"], abs=SEPARATION_ABS)
    paper = PAPER_TABLE_V[name]
    for axis in "xyz":  # and rk4 is as close to the paper as the default
        assert b.metrics["mse"][axis] <= 1.10 * paper["mse"][axis]


@pytest.mark.slow
def test_rk4_and_rk45_both_collision_free(both):
    _, runs = both
    for res in runs.values():
        assert min_separation_per_step(res.positions).min() >= 2 * res.scenario.vehicle.radius
        clearance = obstacle_clearance_per_step(
            res.positions, res.obstacle_centers, res.obstacle_radii, res.scenario.vehicle.radius
        )
        assert clearance.min() >= 0.0  # +inf without obstacles
        assert np.all(np.isfinite(res.states))


def test_fused_inner_loop_with_wind_and_drag():
    cfg = load_scenario("case1").attitude
    rng = np.random.default_rng(5)
    n, sub, dt = 4, cfg.rate_multiple, 0.02 / cfg.rate_multiple
    veh = Vehicle(drag=0.25)
    states = random_states(rng, n, max_angle=0.3)
    thrust, wind = rng.uniform(8, 12, n), rng.uniform(-6, 6, (n, 3))
    gains = [np.tile(np.asarray(g, dtype=float), (n, 1)) for g in (cfg.kp, cfg.ki, cfg.kd)]
    lim = (cfg.integral_limit, cfg.torque_limit)
    setpoints = np.zeros((n, 3))
    ref, i_ref = states.copy(), np.zeros((n, 3))
    for _ in range(sub):
        torque = pid_step(ref, setpoints, i_ref, *gains, dt, *lim)
        ref = step_rk4_numpy(ref, PlantInputs(thrust, torque, wind), dt, veh)
    fast, i_fast = states.copy(), np.zeros((n, 3))
    pid_rk4_substeps(fast, thrust, setpoints, i_fast, *gains, dt, *lim, sub, *plant_arrays(veh), wind, True)
    np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-12)
    calm = states.copy()
    pid_rk4_substeps(calm, thrust, setpoints, np.zeros((n, 3)), *gains, dt, *lim, sub, *plant_arrays(veh),
                     np.zeros((0, 3)), False)
    assert np.max(np.abs(calm - fast)) > 1e-4  # the wind did act


def test_an_rk4_run_with_daqp_imports_none_of_scipys_subpackages():
    """SciPy's integrators and optimizers are imported by the rk45 plant, the slsqp mode and
    waypoint references only (numba itself imports the top package): a fresh process running
    Case 1 with the rk4 plant and DAQP loads none of them, and the rk45 plant does."""
    import subprocess
    import sys

    code = (
        "import sys, swarmpc\n"
        "from swarmpc.bench import truncated\n"
        "sc = truncated(swarmpc.load_scenario('case1'), 3)\n"
        "swarmpc.Simulation(sc, integrator=sys.argv[1]).run()\n"
        "print(sorted({m.split('.')[1] for m in sys.modules if m.startswith('scipy.')} & {'integrate', 'optimize', 'interpolate'}))\n"
    )
    loaded = {}
    for integ in ("rk4", "rk45"):
        done = subprocess.run([sys.executable, "-c", code, integ], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        loaded[integ] = done.stdout.strip().splitlines()[-1]
    assert loaded["rk4"] == "[]"
    assert "integrate" in loaded["rk45"]
