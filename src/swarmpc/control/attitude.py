"""Attitude PID, eq. (19), discretised with forward Euler, with anti-windup."""

from __future__ import annotations

import numpy as np
from numba import njit

from ..scenario.schema import AttitudeConfig


def pid_torques(
    angles: np.ndarray,
    rates: np.ndarray,
    setpoints: np.ndarray,
    integral: np.ndarray,
    kp: np.ndarray,
    ki: np.ndarray,
    kd: np.ndarray,
    dt: float,
    integral_limit: float,
    torque_limit: float,
) -> np.ndarray:
    """Eq. (19) for N agents at once: the one implementation of the attitude PID.

    angles, rates, setpoints: (N, 3) [phi theta psi] (rad), their rates (rad/s) and set-points
    (rad). integral: (N, 3) each agent's integral state, advanced **in place**. kp, ki, kd:
    (N, 3) gains. Returns torques (N, 3), N m.

    Scalar loops that numba compiles (:data:`pid_torques_compiled`, used by :class:`AttitudePID`
    and by the simulator's compiled inner loop); this Python function is the same code uncompiled.
    """
    n = angles.shape[0]
    torque = np.empty((n, 3))
    for i in range(n):
        for axis in range(3):
            err = setpoints[i, axis] - angles[i, axis]
            if axis == 2:
                err = (err + np.pi) % (2.0 * np.pi) - np.pi  # yaw error wrapped to [-pi, pi)
            tau = kp[i, axis] * err + ki[i, axis] * integral[i, axis] - kd[i, axis] * rates[i, axis]
            integral[i, axis] = min(max(integral[i, axis] + dt * err, -integral_limit), integral_limit)  # anti-windup
            torque[i, axis] = min(max(tau, -torque_limit), torque_limit)
    return torque


pid_torques_compiled = njit(cache=True)(pid_torques)
"""numba-compiled :func:`pid_torques` (same source), callable from Python and from compiled code."""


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
