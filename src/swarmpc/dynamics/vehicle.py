"""Physical parameters of one quadcopter (paper, Table I)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Vehicle:
    """Rigid-body parameters; defaults are the paper's Table I.

    Attributes:
        mass: m, kg.
        arm_length: l, m (kept for completeness; thrust and torques are the plant inputs).
        radius: r_ag, the agent's safe radius, m. Two agents collide below 2 r_ag.
        inertia: (I_x, I_y, I_z), kg m^2, the diagonal of the inertia matrix I.
        gravity: g, m/s^2, acting along +z (NED: z points down).
        drag: linear aerodynamic drag coefficient, N s/m; force = drag * (wind - v_I).
            Zero in the paper (no wind); used by wind scenarios only.
    """

    mass: float = 1.0
    arm_length: float = 0.24
    radius: float = 0.3
    inertia: tuple[float, float, float] = (8e-3, 8e-3, 14.2e-3)
    gravity: float = 9.81
    drag: float = 0.0
    inertia_matrix: np.ndarray = field(init=False, repr=False, compare=False)  # (3, 3)
    inertia_inv: np.ndarray = field(init=False, repr=False, compare=False)  # (3,) 1/I

    def __post_init__(self) -> None:
        inertia = np.asarray(self.inertia, dtype=float)
        object.__setattr__(self, "inertia", tuple(float(v) for v in inertia))
        object.__setattr__(self, "inertia_matrix", np.diag(inertia))
        object.__setattr__(self, "inertia_inv", 1.0 / inertia)

    @property
    def hover_thrust(self) -> float:
        """f_t that balances gravity, N."""
        return self.mass * self.gravity


TABLE_I = Vehicle()


def vehicle_of(scenario) -> Vehicle:
    """A scenario's vehicle: its ``[vehicle]`` table (Table I), plus the ``[wind]`` table's drag
    when there is wind."""
    v = scenario.vehicle
    drag = scenario.wind.drag if scenario.wind is not None else 0.0
    return Vehicle(mass=v.mass, arm_length=v.arm_length, radius=v.radius, inertia=v.inertia, gravity=v.gravity,
                   drag=drag)
