"""Plant integrators: advance all agents over one interval with inputs held (zero-order hold).

``rk45`` is SciPy's Dormand-Prince 5(4) (``scipy.integrate.RK45``, what ``solve_ivp(method=
"RK45")`` runs), the paper's ode45, with tight tolerances (rtol 1e-8, atol 1e-10).
``rk4`` is a fixed-step classical Runge-Kutta step, much cheaper and accurate to ~1e-9 m
over a 4 ms interval for these dynamics.

For rk45 the simulator keeps one :class:`RK45Plant` for the whole run: SciPy's solver object is
built once and restarted at every interval, and each interval's first trial step is the step
size the previous interval's last accepted step proposed (as in one continuous ode45 run). The
stand-alone :func:`step_rk45` starts from scratch every call and equals ``solve_ivp`` bit for bit.
Both live in :mod:`.rk45_plant`, which imports SciPy: a run with the rk4 plant does not.

Both evaluate eqs. (1)-(3) with the compiled kernel of :mod:`.compiled` (checked against the
NumPy reference :func:`~.rigid_body.swarm_derivative` in the tests); :func:`step_rk4_numpy`
is the NumPy RK4 kept as a reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np

from ..kernels.plant import rk4
from .rigid_body import swarm_derivative
from .vehicle import Vehicle

if TYPE_CHECKING:
    from .rk45_plant import RK45Plant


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


def step_rk45(states: np.ndarray, inputs: PlantInputs, dt: float, vehicle: Vehicle) -> np.ndarray:
    """:func:`.rk45_plant.step_rk45` (SciPy is imported at the first RK45 step, not with this module)."""
    from .rk45_plant import step_rk45 as from_scratch

    return from_scratch(states, inputs, dt, vehicle)


STEPPERS = {Integrator.RK45: step_rk45, Integrator.RK4: step_rk4}


def plant_step(
    states: np.ndarray, inputs: PlantInputs, dt: float, vehicle: Vehicle, method: Integrator,
    rk45: RK45Plant | None = None,
) -> np.ndarray:
    """Advance all agents by dt with the chosen integrator. For rk45, ``rk45`` (an
    :class:`RK45Plant` for ``vehicle``, kept across calls) carries the step size from call to call;
    without it each call starts from scratch (:func:`step_rk45`)."""
    if rk45 is not None and method == Integrator.RK45:  # the enum or "rk45"
        if rk45.vehicle is not vehicle and rk45.vehicle != vehicle:
            raise ValueError("the RK45Plant was made for another vehicle")
        return rk45.step(states, inputs, dt)
    return STEPPERS[Integrator(method)](states, inputs, dt, vehicle)
