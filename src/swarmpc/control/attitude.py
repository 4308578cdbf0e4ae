"""Attitude PID, eq. (19), discretised with forward Euler, with anti-windup."""

from __future__ import annotations

import numpy as np

from ..scenario.schema import AttitudeConfig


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
        self.integral = np.zeros(3)

    def update(self, angles: np.ndarray, angle_rates: np.ndarray, setpoint: np.ndarray) -> np.ndarray:
        """Torques (3,) N m for angles (3,) rad, their rates (3,) rad/s and set-points (3,) rad."""
        err = setpoint - angles
        err[2] = (err[2] + np.pi) % (2.0 * np.pi) - np.pi  # yaw error wrapped to [-pi, pi)
        torque = self.kp * err + self.ki * self.integral - self.kd * angle_rates
        self.integral = np.clip(self.integral + self.dt * err, -self.integral_limit, self.integral_limit)
        return np.clip(torque, -self.torque_limit, self.torque_limit)
