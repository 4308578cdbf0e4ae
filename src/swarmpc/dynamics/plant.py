"""The plant interface: what :class:`~swarmpc.Simulation` flies.

A plant is any object with one method::

    step(states, inputs, dt) -> states

``states``: (N, 12) every agent's state ``[x y z phi theta psi u v w p q r]`` (NED position m,
ZYX Euler angles rad, body velocity m/s, body rates rad/s; eqs. 1-3); ``inputs``: a
:class:`~swarmpc.dynamics.integrators.PlantInputs` with thrust (N,) N, body torques (N, 3) N m
and the wind (N, 3) m/s (or None), held over the interval; ``dt``: the interval, s (the attitude
loop's, Ts / rate_multiple). It returns the (N, 12) states after dt and must not change its
arguments. A plant may keep state of its own between calls (rotor speeds, a solver's step
size): the simulator calls ``step`` once per inner-loop interval, in order, with the states the
previous call returned.

swarmpc's own plants integrate eqs. (1)-(3): :class:`RK4Plant` (classical RK4, compiled) and
:class:`~swarmpc.dynamics.rk45_plant.RK45Plant` (SciPy's RK45, the paper's ode45); a scenario's
``[simulation] integrator`` chooses between them (:func:`make_plant`).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .integrators import Integrator, PlantInputs, step_rk4
from .vehicle import Vehicle


@runtime_checkable
class Plant(Protocol):
    def step(self, states: np.ndarray, inputs: PlantInputs, dt: float) -> np.ndarray:
        """All agents' states (N, 12) after ``dt`` s with ``inputs`` held."""


class RK4Plant:
    """Eqs. (1)-(3) for ``vehicle``, one classical RK4 step per call (compiled, all agents at once).

    The simulator flies it through the same compiled kernels in one call per control step (the
    attitude PID and the RK4 sub-steps together); ``tests/test_plant.py`` checks that this
    equals stepping it through :meth:`step`."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle

    def step(self, states: np.ndarray, inputs: PlantInputs, dt: float) -> np.ndarray:
        return step_rk4(np.ascontiguousarray(states, dtype=float), inputs, dt, self.vehicle)


def make_plant(integrator: Integrator | str, vehicle: Vehicle) -> Plant:
    """swarmpc's plant for ``[simulation] integrator`` ("rk4" or "rk45")."""
    if Integrator(integrator) is Integrator.RK4:
        return RK4Plant(vehicle)
    from .rk45_plant import RK45Plant  # (imports SciPy)

    return RK45Plant(vehicle)
