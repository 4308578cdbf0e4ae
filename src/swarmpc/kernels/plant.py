"""Compiled (numba) plant kernels: eqs. (1)-(3) and a fixed-step RK4 over all agents at once.

These are the fast twins of :func:`swarmpc.dynamics.rigid_body.swarm_derivative` (the readable
NumPy reference) and :func:`swarmpc.dynamics.integrators.step_rk4_numpy`; the tests check that
they agree to ~1e-13 on random states. They work on plain arrays and scalars so that they can be
called from other compiled code (the simulator's inner loop) without going back to Python.

Shapes: states (N, 12) [x y z phi theta psi u v w p q r]; thrust (N,); torque (N, 3);
inertia (3,); wind (N, 3) (read only when ``has_wind`` and drag > 0).
"""

from __future__ import annotations

import numpy as np
from . import jit

from ..dynamics.vehicle import Vehicle


@jit(fastmath=False)
def derivative_into(states, thrust, torque, mass, gravity, inertia, drag, wind, has_wind, out):
    """Write the (N, 12) time derivative of N rigid bodies into ``out`` (see swarm_derivative)."""
    ix, iy, iz = inertia[0], inertia[1], inertia[2]
    use_wind = has_wind and drag > 0.0
    for n in range(states.shape[0]):
        phi, theta, psi = states[n, 3], states[n, 4], states[n, 5]
        u, v, w = states[n, 6], states[n, 7], states[n, 8]
        p, q, r = states[n, 9], states[n, 10], states[n, 11]
        cf, sf = np.cos(phi), np.sin(phi)
        ct, st = np.cos(theta), np.sin(theta)
        cp, sp = np.cos(psi), np.sin(psi)
        tt = np.tan(theta)
        # R of eq. (2a), ZYX (element (3,3) is c_phi c_theta)
        r00, r01, r02 = ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp
        r10, r11, r12 = ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp
        r20, r21, r22 = -st, sf * ct, cf * ct
        vx = r00 * u + r01 * v + r02 * w  # (1a) v_I = R v_B
        vy = r10 * u + r11 * v + r12 * w
        vz = r20 * u + r21 * v + r22 * w
        fx, fy, fz = 0.0, 0.0, mass * gravity  # gravity along +z (NED)
        if use_wind:
            fx += drag * (wind[n, 0] - vx)
            fy += drag * (wind[n, 1] - vy)
            fz += drag * (wind[n, 2] - vz)
        fbx = r00 * fx + r10 * fy + r20 * fz  # R^T F_I
        fby = r01 * fx + r11 * fy + r21 * fz
        fbz = r02 * fx + r12 * fy + r22 * fz - thrust[n]
        out[n, 0] = vx
        out[n, 1] = vy
        out[n, 2] = vz
        out[n, 3] = p + sf * tt * q + cf * tt * r  # (1b) T omega_B, eq. (2b)
        out[n, 4] = cf * q - sf * r
        out[n, 5] = sf / ct * q + cf / ct * r
        out[n, 6] = fbx / mass - (q * w - r * v)  # (3a) v_B' = F/m - omega x v_B
        out[n, 7] = fby / mass - (r * u - p * w)
        out[n, 8] = fbz / mass - (p * v - q * u)
        lx, ly, lz = ix * p, iy * q, iz * r  # (3b) omega' = I^-1 (T - omega x I omega)
        out[n, 9] = (torque[n, 0] - (q * lz - r * ly)) / ix
        out[n, 10] = (torque[n, 1] - (r * lx - p * lz)) / iy
        out[n, 11] = (torque[n, 2] - (p * ly - q * lx)) / iz


@jit
def rk4_inplace(states, thrust, torque, dt, mass, gravity, inertia, drag, wind, has_wind, k1, k2, k3, k4, tmp):
    """One classical RK4 step of ``states`` (N, 12) over dt, inputs held, in place.

    k1..k4 and tmp are (N, 12) scratch arrays (no allocation here)."""
    n_ag, dim = states.shape
    derivative_into(states, thrust, torque, mass, gravity, inertia, drag, wind, has_wind, k1)
    for i in range(n_ag):
        for j in range(dim):
            tmp[i, j] = states[i, j] + 0.5 * dt * k1[i, j]
    derivative_into(tmp, thrust, torque, mass, gravity, inertia, drag, wind, has_wind, k2)
    for i in range(n_ag):
        for j in range(dim):
            tmp[i, j] = states[i, j] + 0.5 * dt * k2[i, j]
    derivative_into(tmp, thrust, torque, mass, gravity, inertia, drag, wind, has_wind, k3)
    for i in range(n_ag):
        for j in range(dim):
            tmp[i, j] = states[i, j] + dt * k3[i, j]
    derivative_into(tmp, thrust, torque, mass, gravity, inertia, drag, wind, has_wind, k4)
    h6 = dt / 6.0
    for i in range(n_ag):
        for j in range(dim):
            states[i, j] = states[i, j] + h6 * (k1[i, j] + 2.0 * k2[i, j] + 2.0 * k3[i, j] + k4[i, j])


@jit
def euler_rates_into(states, out):
    """[phi' theta' psi'] = T(phi, theta) omega_B (eq. 1b) for (N, 12) states, into out (N, 3)."""
    for n in range(states.shape[0]):
        phi, theta = states[n, 3], states[n, 4]
        p, q, r = states[n, 9], states[n, 10], states[n, 11]
        cf, sf = np.cos(phi), np.sin(phi)
        ct, tt = np.cos(theta), np.tan(theta)
        out[n, 0] = p + sf * tt * q + cf * tt * r
        out[n, 1] = cf * q - sf * r
        out[n, 2] = sf / ct * q + cf / ct * r


_EMPTY_WIND = np.zeros((0, 3))


def plant_arrays(vehicle: Vehicle) -> tuple[float, float, np.ndarray, float]:
    """(mass, gravity, inertia (3,), drag) as the kernels take them."""
    return float(vehicle.mass), float(vehicle.gravity), np.asarray(vehicle.inertia, dtype=float), float(vehicle.drag)


def derivative(states: np.ndarray, thrust: np.ndarray, torque: np.ndarray, vehicle: Vehicle,
               wind: np.ndarray | None = None) -> np.ndarray:
    """Compiled twin of ``swarm_derivative``: (N, 12) -> (N, 12)."""
    states = np.ascontiguousarray(states, dtype=float)
    out = np.empty_like(states)
    mass, gravity, inertia, drag = plant_arrays(vehicle)
    w = _EMPTY_WIND if wind is None else np.ascontiguousarray(wind, dtype=float)
    derivative_into(states, np.ascontiguousarray(thrust, dtype=float), np.ascontiguousarray(torque, dtype=float),
                    mass, gravity, inertia, drag, w, wind is not None, out)
    return out


def rk4(states: np.ndarray, thrust: np.ndarray, torque: np.ndarray, dt: float, vehicle: Vehicle,
        wind: np.ndarray | None = None) -> np.ndarray:
    """Compiled RK4 step over dt (a new array; the input is not modified)."""
    out = np.array(states, dtype=float, order="C", copy=True)
    scratch = [np.empty_like(out) for _ in range(5)]
    mass, gravity, inertia, drag = plant_arrays(vehicle)
    w = _EMPTY_WIND if wind is None else np.ascontiguousarray(wind, dtype=float)
    rk4_inplace(out, np.ascontiguousarray(thrust, dtype=float), np.ascontiguousarray(torque, dtype=float),
                float(dt), mass, gravity, inertia, drag, w, wind is not None, *scratch)
    return out
