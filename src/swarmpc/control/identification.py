"""Identify the closed attitude loop as the first-order lag used by the planar prediction model.

The planar LAMPC (with ``attitude_lag`` tau > 0) assumes the realised virtual input follows the
commanded one as u_act(k) = a u_act(k-1) + (1 - a) u_cmd(k), a = exp(-Ts / tau). This module
measures a for the actual PID + rigid body: a roll set-point step, sampled at the MPC rate, fitted
by least squares. The "safe" preset's tau = 0.05 s comes from this fit on Table I and the default
PID (see tests/test_identification.py).
"""

from __future__ import annotations

import numpy as np

from ..dynamics.integrators import Integrator, PlantInputs, plant_step
from ..dynamics.rigid_body import euler_rates
from ..dynamics.state import ANG, S, STATE_DIM
from ..dynamics.vehicle import Vehicle
from ..scenario.schema import AttitudeConfig
from .attitude import AttitudePID


def roll_step_response(config: AttitudeConfig, vehicle: Vehicle, ts: float, steps: int = 40,
                       amplitude: float = 0.1) -> np.ndarray:
    """sin(phi) / sin(amplitude) at k = 0..steps-1 after a roll set-point step at k = 0, hovering."""
    sub = config.rate_multiple
    pid = AttitudePID(config, ts / sub)
    state = np.zeros((1, STATE_DIM))
    setpoint = np.array([amplitude, 0.0, 0.0])
    thrust = np.array([vehicle.hover_thrust])
    out = []
    for _ in range(steps):
        out.append(np.sin(state[0, S.PHI]) / np.sin(amplitude))
        for _ in range(sub):
            torque = pid.update(state[0, ANG], euler_rates(state)[0], setpoint)
            state = plant_step(state, PlantInputs(thrust, torque[None]), ts / sub, vehicle, Integrator.RK4)
    return np.array(out)


def identify_attitude_lag(config: AttitudeConfig, vehicle: Vehicle, ts: float) -> float:
    """tau (s) of the first-order lag that best fits :func:`roll_step_response`.

    The model's step response, with the command applied from step 0, is 1 - a^(k+1) for the
    input acting over step k; the measured sample at k+1 is the attitude reached at its end.
    """
    resp = roll_step_response(config, vehicle, ts)
    k = np.arange(1, resp.size)
    grid = np.linspace(0.05, 0.98, 931)
    errors = [np.sum((resp[1:] - (1.0 - a**k)) ** 2) for a in grid]
    a = float(grid[int(np.argmin(errors))])
    return -ts / np.log(a)
