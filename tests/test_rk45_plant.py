"""The rk45 plant (:class:`RK45Plant`): SciPy's RK45 reused across intervals with the step carried.

Reference: the plain ``solve_ivp(rhs, (0, dt), y, method="RK45", rtol=1e-8, atol=1e-10)`` call the
simulator made per 4 ms sub-step before (kept here as :func:`solve_ivp_step`), with the NumPy
right-hand side :func:`swarm_derivative` (eqs. 1-3), independent of the compiled kernel.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import RK45, solve_ivp

from swarmpc import Simulation, load_scenario
from swarmpc.dynamics import TABLE_I, Vehicle, swarm_derivative
from swarmpc.kernels.plant import derivative_into, plant_arrays
from swarmpc.dynamics.integrators import Integrator, PlantInputs, plant_step
from swarmpc.dynamics.vehicle import vehicle_of
from swarmpc.dynamics.rk45_plant import RK45_ATOL, RK45_RTOL, RK45Plant, _RestartableRK45, step_rk45
from test_dynamics import random_states

DT = 0.004  # the inner-loop interval (s)


def solve_ivp_step(states, inputs, dt, vehicle, rhs_numpy=False):
    """The old plant step: one solve_ivp RK45 call over [0, dt], inputs held."""
    shape = states.shape
    mass, gravity, inertia, drag = plant_arrays(vehicle)
    wind = np.zeros((0, 3)) if inputs.wind is None else np.ascontiguousarray(inputs.wind, dtype=float)

    def rhs(_t, y):
        if rhs_numpy:
            return swarm_derivative(y.reshape(shape), inputs.thrust, inputs.torque, vehicle, wind=inputs.wind).ravel()
        out = np.empty(shape)
        derivative_into(y.reshape(shape), np.ascontiguousarray(inputs.thrust, dtype=float),
                        np.ascontiguousarray(inputs.torque, dtype=float), mass, gravity, inertia, drag, wind,
                        inputs.wind is not None, out)
        return out.ravel()

    sol = solve_ivp(rhs, (0.0, dt), states.ravel(), method="RK45", rtol=RK45_RTOL, atol=RK45_ATOL)
    assert sol.success
    return sol.y[:, -1].reshape(shape)


def random_case(rng, n, max_angle=0.4, wind=False):
    s = random_states(rng, n, max_angle, position=10.0, velocity=4.0, rate=2.0)
    inputs = PlantInputs(rng.uniform(5, 15, n), rng.uniform(-0.05, 0.05, (n, 3)),
                         rng.uniform(-5, 5, (n, 3)) if wind else None)
    return s, inputs


@pytest.mark.parametrize("n", [1, 3, 20])
def test_from_scratch_equals_solve_ivp_bit_for_bit(n):
    """Without a carried step (the first interval, and step_rk45) the numbers are solve_ivp's."""
    rng = np.random.default_rng(n)
    veh = Vehicle(drag=0.2)
    for wind in (False, True):
        states, inputs = random_case(rng, n, wind=wind)
        ref = solve_ivp_step(states, inputs, DT, veh)
        assert np.array_equal(step_rk45(states, inputs, DT, veh), ref)
        assert np.array_equal(RK45Plant(veh).step(states, inputs, DT), ref)
        assert np.array_equal(plant_step(states, inputs, DT, veh, Integrator.RK45), ref)


@pytest.mark.parametrize("seed", range(4))
def test_carried_step_agrees_with_solve_ivp(seed):
    """One interval with any carried step (the usual one >= dt, a tiny one, one that is rejected)
    is within ~1e-9 m (and rad, m/s, rad/s) of the old solve_ivp call: both are RK45 at rtol 1e-8."""
    rng = np.random.default_rng(100 + seed)
    n = 3
    plant = RK45Plant(TABLE_I)
    worst = 0.0
    for h in (10 * DT, DT, 0.37 * DT, 1e-6, 3.0):
        for _ in range(10):
            states, inputs = random_case(rng, n, max_angle=1.0)
            plant.h_next = h
            out = plant.step(states, inputs, DT)
            worst = max(worst, np.abs(out - solve_ivp_step(states, inputs, DT, TABLE_I, rhs_numpy=True)).max())
    assert worst < 1e-9
    # and over a long, demanding interval the error control still holds it to the tolerance
    states, inputs = random_case(rng, n, max_angle=1.0)
    plant.h_next = 0.5
    out = plant.step(states, inputs, 0.5)
    ref = solve_ivp_step(states, inputs, 0.5, TABLE_I, rhs_numpy=True)
    np.testing.assert_allclose(out, ref, rtol=1e-6, atol=1e-7)


def test_restart_equals_a_new_solver_bit_for_bit():
    """_RestartableRK45.restart leaves the solver as SciPy's constructor would (with first_step),
    including through rejected steps (a first step far too large for the interval)."""
    rng = np.random.default_rng(7)
    states, inputs = random_case(rng, 3, max_angle=1.0)
    shape = states.shape
    mass, gravity, inertia, drag = plant_arrays(TABLE_I)

    def rhs(_t, y):
        out = np.empty(shape)
        derivative_into(y.reshape(shape), inputs.thrust, inputs.torque, mass, gravity, inertia, drag,
                        np.zeros((0, 3)), False, out)
        return out.ravel()

    used = _RestartableRK45(rhs, 0.0, rng.normal(size=36), 0.3, rtol=RK45_RTOL, atol=RK45_ATOL)
    while used.status == "running":
        used.step()
    for t_bound, first in ((0.5, 0.5), (DT, DT), (DT, 1e-5)):
        fresh = RK45(rhs, 0.0, states.ravel().copy(), t_bound, rtol=RK45_RTOL, atol=RK45_ATOL, first_step=first)
        used.restart(states.ravel().copy(), t_bound, first)
        for attr in ("t", "t_bound", "direction", "status", "t_old", "h_abs", "nfev"):
            assert getattr(used, attr) == getattr(fresh, attr), attr
        assert np.array_equal(used.f, fresh.f) and np.array_equal(used.y, fresh.y)
        steps = 0
        while fresh.status == "running":
            fresh.step()
            used.step()
            steps += 1
            assert used.t == fresh.t and np.array_equal(used.y, fresh.y), steps
            assert used.h_abs == fresh.h_abs and used.nfev == fresh.nfev
        assert used.status == fresh.status == "finished"
        if t_bound == 0.5:
            assert fresh.nfev > 6 * steps + 1  # steps were rejected on the way
    with pytest.raises(ValueError):
        used.restart(states.ravel(), DT, 2 * DT)


def test_plant_bookkeeping_shapes_and_zero_interval():
    rng = np.random.default_rng(3)
    plant = RK45Plant(TABLE_I)
    states, inputs = random_case(rng, 3)
    before = states.copy()
    out = plant.step(states, inputs, DT)
    assert np.array_equal(states, before) and not np.shares_memory(out, states)
    assert plant.intervals == 1 and plant.evaluations == 8 and plant.h_next >= DT  # solve_ivp's first interval
    out2 = plant.step(out, inputs, DT)
    assert plant.evaluations == 15  # then one step: f(t0) + 6 stages
    np.testing.assert_allclose(out2, solve_ivp_step(out, inputs, DT, TABLE_I), atol=1e-12)
    same = plant.step(out2, inputs, 0.0)  # an empty interval: the state, copied
    assert np.array_equal(same, out2) and not np.shares_memory(same, out2)
    one, one_in = random_case(rng, 1, wind=True)  # another number of agents: rebuilt
    assert np.array_equal(plant.step(one, one_in, DT), solve_ivp_step(one, one_in, DT, TABLE_I))
    with pytest.raises(ValueError):
        plant_step(one, one_in, DT, Vehicle(mass=2.0), Integrator.RK45, plant)
    evals = plant.evaluations  # through plant_step (enum or string, an equal vehicle) the step is carried
    plant_step(one, one_in, DT, dataclasses.replace(TABLE_I), "rk45", plant)
    assert plant.intervals == 5 and plant.evaluations == evals + 7


def test_closed_loop_with_carried_step_matches_from_scratch():
    """Case 2 (the rk45 default), 150 control steps: the simulator's plant (step carried) against
    one that restarts every sub-step with SciPy's initial step selection (solve_ivp's numbers)."""
    sc = load_scenario("case2")
    runs = {}
    for carry in (True, False):
        sim = Simulation(sc, plant=RK45Plant(vehicle_of(sc), carry_step=carry))
        for _ in range(150):
            sim.step()
        runs[carry] = sim
    a, b = runs[True], runs[False]
    np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-8)
    assert a.plant.intervals == 150 * sc.attitude.rate_multiple
    assert a.plant.evaluations < 7.1 * a.plant.intervals < b.plant.evaluations


def test_without_restart_the_same_numbers(monkeypatch):
    """Where SciPy's solver could not be restarted, a new one per interval with first_step = the
    carried step gives the same numbers bit for bit (so restart is only a saving)."""
    rng = np.random.default_rng(11)
    states, inputs = random_case(rng, 3, max_angle=0.8, wind=True)
    veh = Vehicle(drag=0.1)

    def run():
        plant, s, out = RK45Plant(veh), states.copy(), []
        for k in range(40):
            torque = inputs.torque * np.cos(0.3 * k)  # inputs change from interval to interval
            s = plant.step(s, PlantInputs(inputs.thrust, torque, inputs.wind), DT if k % 9 else 5 * DT)
            out.append((s.copy(), plant.h_next, plant.evaluations))
        return plant, out

    restarted, a = run()
    assert restarted._restartable
    monkeypatch.setattr(_RestartableRK45, "can_restart", classmethod(lambda cls, solver: False))
    rebuilt, b = run()
    assert not rebuilt._restartable
    for (sa, ha, ea), (sb, hb, eb) in zip(a, b):
        assert np.array_equal(sa, sb) and ha == hb and ea == eb
