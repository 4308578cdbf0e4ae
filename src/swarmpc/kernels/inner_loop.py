"""The inner loop between two MPC steps: every agent's attitude PID (eq. 19) and the plant, run
``rate_multiple`` times with inputs held over each sub-interval.

With the ``rk4`` plant the whole loop (PID + RK4 sub-steps for all agents) is one compiled call,
:func:`pid_rk4_substeps`; the ``rk45`` plant keeps SciPy's RK45 (one solver per run,
:class:`~swarmpc.dynamics.rk45_plant.RK45Plant`) and calls the compiled PID between its
intervals. Both use :func:`swarmpc.control.attitude.pid_torques` (the one implementation of
eq. 19) on (N, 3) arrays. The PID states stay the agents' own: the simulator
gathers them into an (N, 3) array for the arithmetic and hands them back.
"""

from __future__ import annotations

import numpy as np
from . import jit

from .attitude import pid_torques_compiled
from .plant import euler_rates_into, rk4_inplace
from ..dynamics.state import S

_PHI, _THETA, _PSI = int(S.PHI), int(S.THETA), int(S.PSI)  # plain ints: constants in compiled code


@jit(inline="always")
def _angles_into(states, angles):
    """angles[i] = [phi theta psi] of states[i]."""
    for i in range(states.shape[0]):
        angles[i, 0] = states[i, _PHI]
        angles[i, 1] = states[i, _THETA]
        angles[i, 2] = states[i, _PSI]


@jit
def pid_rk4_substeps(states, thrust, setpoints, integral, kp, ki, kd, dt_in, integral_limit, torque_limit,
                     substeps, mass, gravity, inertia, drag, wind, has_wind):
    """Advance ``states`` (N, 12) in place over ``substeps`` intervals of dt_in: at each, the PID
    turns ``setpoints`` (N, 3) into torques (``integral`` (N, 3) advanced in place), then one RK4
    step with thrust (N,) and those torques held. Returns whether every state is finite after."""
    n = states.shape[0]
    angles = np.empty((n, 3))
    rates = np.empty((n, 3))
    k1 = np.empty_like(states)
    k2 = np.empty_like(states)
    k3 = np.empty_like(states)
    k4 = np.empty_like(states)
    tmp = np.empty_like(states)
    for _ in range(substeps):
        _angles_into(states, angles)
        euler_rates_into(states, rates)
        torque = pid_torques_compiled(angles, rates, setpoints, integral, kp, ki, kd, dt_in, integral_limit,
                                      torque_limit)
        rk4_inplace(states, thrust, torque, dt_in, mass, gravity, inertia, drag, wind, has_wind,
                    k1, k2, k3, k4, tmp)
    return np.all(np.isfinite(states))


@jit
def pid_step(states, setpoints, integral, kp, ki, kd, dt_in, integral_limit, torque_limit):
    """One PID update for all agents from their states (N, 12): torques (N, 3)."""
    n = states.shape[0]
    angles = np.empty((n, 3))
    rates = np.empty((n, 3))
    _angles_into(states, angles)
    euler_rates_into(states, rates)
    return pid_torques_compiled(angles, rates, setpoints, integral, kp, ki, kd, dt_in, integral_limit, torque_limit)
