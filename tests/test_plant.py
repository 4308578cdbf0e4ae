"""The plant interface: Simulation flies any object with ``step(states, inputs, dt)``; swarmpc's
RK4 plant flown through that interface equals its compiled one-call inner loop."""

from __future__ import annotations

import numpy as np
import pytest

import swarmpc
from swarmpc.scenario import parse_scenario


def _short(name: str, duration: float, integrator: str = "rk4") -> swarmpc.Scenario:
    data = swarmpc.load_scenario(name).model_dump(mode="json")
    data["duration"] = duration
    data["simulation"]["integrator"] = integrator
    return parse_scenario(data, "test")


class CountingPlant:
    """A plant of one's own: here swarmpc's RK4 behind the interface, counting its calls."""

    def __init__(self, vehicle) -> None:
        self.inner = swarmpc.RK4Plant(vehicle)
        self.calls = 0

    def step(self, states, inputs, dt):
        self.calls += 1
        assert states.shape == (3, 12) and inputs.thrust.shape == (3,) and inputs.torque.shape == (3, 3)
        return self.inner.step(states, inputs, dt)


def test_any_plant_flies_through_the_interface_as_the_compiled_loop_does():
    sc = _short("case1", 2.0)
    plant = CountingPlant(swarmpc.vehicle_of(sc))
    mine = swarmpc.Simulation(sc, plant=plant).run()
    fused = swarmpc.Simulation(sc).run()
    assert plant.calls == sc.steps * sc.attitude.rate_multiple
    np.testing.assert_allclose(mine.states, fused.states, rtol=0, atol=1e-9)


def test_both_builtin_plants_implement_the_interface():
    sc = _short("case1", 0.1)
    vehicle = swarmpc.vehicle_of(sc)
    states = np.zeros((2, 12))
    states[:, 2] = -1.0
    inputs = swarmpc.PlantInputs(np.full(2, vehicle.hover_thrust), np.zeros((2, 3)))
    for plant in (swarmpc.RK4Plant(vehicle), swarmpc.RK45Plant(vehicle)):
        assert isinstance(plant, swarmpc.Plant)
        after = plant.step(states, inputs, 0.004)
        np.testing.assert_allclose(after, states, atol=1e-12)  # hover thrust holds a level vehicle at rest


def test_a_plant_that_is_not_one_is_refused():
    sc = _short("case1", 0.1)
    with pytest.raises(TypeError, match="step"):
        swarmpc.Simulation(sc, plant=object())


class WrongShape:
    def step(self, states, inputs, dt):
        return states[:, :6]


def test_a_plant_returning_the_wrong_shape_is_refused():
    sim = swarmpc.Simulation(_short("case1", 0.1), plant=WrongShape())
    with pytest.raises(ValueError, match="shape"):
        sim.step()
