"""Attitude PID, eq. (19), discretised with forward Euler, with anti-windup."""

from __future__ import annotations

import numpy as np

from ..kernels.attitude import pid_torques, pid_torques_compiled
from ..scenario.schema import AttitudeConfig


def _row(v: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(v, dtype=float).reshape(1, 3)


class AttitudePID:
    """Three decoupled PIDs on [phi, theta, psi] producing body torques [tau_x, tau_y, tau_z].

    T = K_P E + K_I ∫E dt + K_D Ė  (19), E = angle set-point minus angle.

    Discretisation (forward Euler at the inner-loop period dt): the integral is
    I_{n+1} = I_n + dt E_n, clamped to ±integral_limit (anti-windup). The derivative term uses
    the measured Euler-angle rates, Ė = -[phi' theta' psi'] between set-point changes; this is
    (19) without the derivative kick each time the MPC moves the set-point at 50 Hz.
    Torques are clamped to ±torque_limit per axis.
    """

    def __init__(self, config: AttitudeConfig, dt: float) -> None:
        self.kp = np.asarray(config.kp, dtype=float)
        self.ki = np.asarray(config.ki, dtype=float)
        self.kd = np.asarray(config.kd, dtype=float)
        self.dt = dt
        self.integral_limit = config.integral_limit
        self.torque_limit = config.torque_limit
        self.integral = np.zeros(3)  # this agent's integral state, advanced in place by update()
        self._kp, self._ki, self._kd = (g.reshape(1, 3) for g in (self.kp, self.ki, self.kd))

    def update(self, angles: np.ndarray, angle_rates: np.ndarray, setpoint: np.ndarray) -> np.ndarray:
        """Torques (3,) N m for angles (3,) rad, their rates (3,) rad/s and set-points (3,) rad."""
        torque = pid_torques_compiled(
            _row(angles), _row(angle_rates), _row(setpoint), self.integral.reshape(1, 3),
            self._kp, self._ki, self._kd, self.dt, self.integral_limit, self.torque_limit,
        )
        return torque[0]
