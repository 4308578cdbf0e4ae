"""The attitude PID, eq. (19), on (N, 3) arrays: one source, run as Python and compiled.

:func:`pid_torques` is plain Python over scalars in loops; :data:`pid_torques_compiled` is the
same source compiled, called by the inner loop (:mod:`.inner_loop`) and by
:class:`~swarmpc.control.attitude.AttitudePID`.
"""

from __future__ import annotations

import numpy as np
from . import jit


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


pid_torques_compiled = jit(pid_torques)
"""numba-compiled :func:`pid_torques` (same source), callable from Python and from compiled code."""

