"""The braking model behind the terminal braking rows: how far a vehicle needs to stop."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Braking rows assume this fraction of the hover thrust (the altitude MPC may lower the thrust).
BRAKING_THRUST = 0.75


@dataclass(frozen=True)
class Braking:
    """A bound on the horizontal distance a vehicle needs to stop, m.

    decel: deceleration the input bound allows, a_b = |u|_max f_t / m (m/s^2, taken at a thrust
    below hover). jerk: how fast the acceleration can turn, g |Δu|_max / Ts (m/s^3). lag: the
    attitude loop's lag, s. From speed v and acceleration a (>= 0 along the motion) the vehicle
    first turns its acceleration round, t_r = lag + (a + a_b) / jerk, covering at most
    v t_r + a t_r^2 / 2 and reaching v_1 = v + a t_r, then brakes over v_1^2 / (2 a_b).
    """

    decel: float
    jerk: float
    lag: float

    @classmethod
    def of(cls, planar, gravity: float, ts: float) -> "Braking":
        """The model of an x-y MPC's settings ``planar`` (``[planar_mpc]``: |u|_max, |Δu|_max,
        lag), g (m/s^2) and Ts (s), at BRAKING_THRUST of the hover thrust."""
        return cls(decel=BRAKING_THRUST * planar.input_bound * gravity, jerk=gravity * planar.delta_bound / ts,
                   lag=planar.attitude_lag)

    def distance(self, speed, accel):
        """d_stop, m, from speed v (m/s) and acceleration a (m/s^2): floats or arrays alike."""
        a = np.maximum(accel, 0.0)
        t_r = self.lag + (a + self.decel) / self.jerk
        v1 = speed + a * t_r
        return speed * t_r + 0.5 * a * t_r * t_r + v1 * v1 / (2.0 * self.decel)
