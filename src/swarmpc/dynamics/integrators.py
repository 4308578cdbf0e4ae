"""Plant integrators: advance all agents over one interval with inputs held (zero-order hold).

``rk45`` is SciPy's ``solve_ivp`` Dormand-Prince, the paper's ode45, with tight tolerances.
``rk4`` is a fixed-step classical Runge-Kutta step, much cheaper and accurate to ~1e-9 m
over a 4 ms interval for these dynamics.

Both evaluate eqs. (1)-(3) with the compiled kernel of :mod:`.compiled` (checked against the
NumPy reference :func:`~.rigid_body.swarm_derivative` in the tests); :func:`step_rk4_numpy`
is the NumPy RK4 kept as a reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from scipy.integrate import solve_ivp

from .compiled import derivative_into, plant_arrays, rk4
from .rigid_body import swarm_derivative
from .vehicle import Vehicle


class Integrator(str, Enum):
    """Plant integration method."""

    RK45 = "rk45"
    RK4 = "rk4"


@dataclass(frozen=True)
class PlantInputs:
    """Inputs held over one integration interval, for N agents.

    thrust: (N,) N. torque: (N, 3) N m. wind: (N, 3) m/s inertial, or None.
    """

    thrust: np.ndarray
    torque: np.ndarray
    wind: np.ndarray | None = None


RK45_RTOL = 1e-8
RK45_ATOL = 1e-10


def step_rk45(states: np.ndarray, inputs: PlantInputs, dt: float, vehicle: Vehicle) -> np.ndarray:
    """Integrate (N, 12) states over dt with solve_ivp RK45 (ode45), inputs held."""
    shape = states.shape
    thrust = np.ascontiguousarray(inputs.thrust, dtype=float)
    torque = np.ascontiguousarray(inputs.torque, dtype=float)
    has_wind = inputs.wind is not None
    wind = np.ascontiguousarray(inputs.wind, dtype=float) if has_wind else np.zeros((0, 3))
    mass, gravity, inertia, drag = plant_arrays(vehicle)

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        out = np.empty(shape)
        derivative_into(y.reshape(shape), thrust, torque, mass, gravity, inertia, drag, wind, has_wind, out)
        return out.ravel()

    sol = solve_ivp(rhs, (0.0, dt), states.ravel(), method="RK45", rtol=RK45_RTOL, atol=RK45_ATOL)
    if not sol.success:  # pragma: no cover - RK45 on a smooth 4 ms interval does not fail
        raise RuntimeError(f"plant integration failed: {sol.message}")
    return sol.y[:, -1].reshape(shape)


def step_rk4(states: np.ndarray, inputs: PlantInputs, dt: float, vehicle: Vehicle) -> np.ndarray:
    """One classical RK4 step of (N, 12) states over dt, inputs held (compiled, all agents at once)."""
    return rk4(states, inputs.thrust, inputs.torque, dt, vehicle, inputs.wind)


def step_rk4_numpy(states: np.ndarray, inputs: PlantInputs, dt: float, vehicle: Vehicle) -> np.ndarray:
    """The same RK4 step in NumPy on :func:`swarm_derivative` (the reference for the compiled one)."""

    def f(y: np.ndarray) -> np.ndarray:
        return swarm_derivative(y, inputs.thrust, inputs.torque, vehicle, wind=inputs.wind)

    k1 = f(states)
    k2 = f(states + 0.5 * dt * k1)
    k3 = f(states + 0.5 * dt * k2)
    k4 = f(states + dt * k3)
    return states + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


STEPPERS = {Integrator.RK45: step_rk45, Integrator.RK4: step_rk4}


def plant_step(
    states: np.ndarray, inputs: PlantInputs, dt: float, vehicle: Vehicle, method: Integrator
) -> np.ndarray:
    """Advance all agents by dt with the chosen integrator."""
    return STEPPERS[Integrator(method)](states, inputs, dt, vehicle)
