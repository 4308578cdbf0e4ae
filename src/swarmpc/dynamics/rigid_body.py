"""The "real" quadcopter: the 12-state rigid body of eqs. (1)-(3).

Pure functions ``f(state, input, *, params)``; no hidden state. The batched form
:func:`swarm_derivative` (all agents at once) is the one implementation; the single-agent
:func:`state_derivative` is a view of it.
"""

from __future__ import annotations

import numpy as np

from ..kernels.rigid_body import _inertial_velocities_into, _rotation_elements, _rotations_into
from .state import ANG, POS, RATE_B, VEL_B, S
from .vehicle import TABLE_I, Vehicle


def rotation_matrices(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Body-to-inertial rotations R (eq. 2a), ZYX Euler angles, shape (..., 3, 3).

    The paper prints element (3,3) as c_phi t_theta; the ZYX rotation has c_phi c_theta,
    which is what is used here (docs/design.md).
    """
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    rot = np.empty(np.shape(phi) + (3, 3))
    if rot.shape[:-2] == (1,):  # one attitude (an agent's own state): the same IEEE products, on scalars
        rot[0] = _rotation_elements(float(cf[0]), float(sf[0]), float(ct[0]), float(st[0]), float(cp[0]), float(sp[0]))
        return rot
    if rot.ndim == 3:  # a batch (N,): the same products, compiled (no FMA contraction: the same IEEE results)
        _rotations_into(cf, sf, ct, st, cp, sp, rot)
        return rot
    for i, row in enumerate(_rotation_elements(cf, sf, ct, st, cp, sp)):
        for j, value in enumerate(row):
            rot[..., i, j] = value
    return rot


def rotation_matrix(phi: float, theta: float, psi: float) -> np.ndarray:
    """R of eq. (2a) for one attitude, shape (3, 3)."""
    return rotation_matrices(np.asarray(phi), np.asarray(theta), np.asarray(psi))


def euler_rate_matrices(phi: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """T of eq. (2b): [phi' theta' psi']^T = T [p q r]^T, shape (..., 3, 3)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, tt = np.cos(theta), np.tan(theta)
    mat = np.zeros(np.shape(phi) + (3, 3))
    mat[..., 0, 0] = 1.0
    mat[..., 0, 1] = sf * tt
    mat[..., 0, 2] = cf * tt
    mat[..., 1, 1] = cf
    mat[..., 1, 2] = -sf
    mat[..., 2, 1] = sf / ct
    mat[..., 2, 2] = cf / ct
    return mat


def swarm_derivative(
    states: np.ndarray,
    thrust: np.ndarray,
    torque: np.ndarray,
    vehicle: Vehicle | None = None,
    *,
    wind: np.ndarray | None = None,
) -> np.ndarray:
    """Time derivative of N rigid bodies at once, eqs. (1a)-(1b), (3a)-(3b).

    Args:
        states: (N, 12) [x y z phi theta psi u v w p q r] (m, rad, m/s, rad/s).
        thrust: (N,) f_t, total rotor thrust along -z_B, N.
        torque: (N, 3) [tau_x tau_y tau_z], body torques, N m.
        vehicle: parameters shared by all agents; None means Table I.
        wind: (N, 3) inertial wind velocity at each agent, m/s; with ``vehicle.drag`` > 0 it
            adds the force drag * (wind - v_I). None means still air.

    Returns:
        (N, 12) derivative.

    Forces in {B}: gravity R^T [0 0 mg]^T plus thrust [0 0 -f_t]^T (eq. 4), so that
    (3a) gives  v_B' = F/m - omega_B x v_B  and (3b) gives
    omega_B' = I^-1 (T - omega_B x I omega_B).
    """
    veh = TABLE_I if vehicle is None else vehicle
    ang = states[:, ANG]
    v_b = states[:, VEL_B]
    omega = states[:, RATE_B]
    rot = rotation_matrices(ang[:, 0], ang[:, 1], ang[:, 2])  # (N, 3, 3)
    v_i = np.einsum("nij,nj->ni", rot, v_b)

    force_i = np.zeros_like(v_i)
    force_i[:, 2] = veh.mass * veh.gravity
    if wind is not None and veh.drag > 0.0:
        force_i += veh.drag * (wind - v_i)
    force_b = np.einsum("nji,nj->ni", rot, force_i)  # R^T F_I
    force_b[:, 2] -= thrust

    inertia = np.asarray(veh.inertia)
    out = np.empty_like(states)
    out[:, POS] = v_i  # (1a)
    out[:, ANG] = np.einsum("nij,nj->ni", euler_rate_matrices(ang[:, 0], ang[:, 1]), omega)  # (1b)
    out[:, VEL_B] = force_b / veh.mass - _cross(omega, v_b)  # (3a)
    out[:, RATE_B] = (torque - _cross(omega, inertia * omega)) / inertia  # (3b)
    return out


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a x b for (N, 3) arrays (np.cross is several times slower on small arrays)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def state_derivative(
    state: np.ndarray,
    thrust: float,
    torque: np.ndarray,
    vehicle: Vehicle | None = None,
    *,
    wind: np.ndarray | None = None,
) -> np.ndarray:
    """Derivative of one quadcopter's 12-vector; see :func:`swarm_derivative`.

    Args:
        state: (12,) plant state. thrust: f_t, N. torque: (3,) N m.
        vehicle: None means Table I. wind: (3,) m/s or None.
    Returns:
        (12,) derivative.
    """
    w = None if wind is None else np.asarray(wind, dtype=float).reshape(1, 3)
    return swarm_derivative(
        np.asarray(state, dtype=float).reshape(1, -1),
        np.atleast_1d(np.asarray(thrust, dtype=float)),
        np.asarray(torque, dtype=float).reshape(1, 3),
        vehicle,
        wind=w,
    )[0]


def inertial_velocities(states: np.ndarray) -> np.ndarray:
    """v_I = R v_B (eq. 1a) for states (N, 12) -> (N, 3), in one compiled pass (R's elements as
    :func:`rotation_matrices` forms them, each row's three products summed left to right:
    within an ulp or two of ``np.einsum("nij,nj->ni", R, v_B)``, which pairs them its own way)."""
    states = np.ascontiguousarray(states, dtype=float)
    out = np.empty((states.shape[0], 3))
    _inertial_velocities_into(states, out)
    return out




def euler_rates(states: np.ndarray) -> np.ndarray:
    """[phi' theta' psi'] = T omega_B (eq. 1b) for states (N, 12) -> (N, 3)."""
    mat = euler_rate_matrices(states[:, S.PHI], states[:, S.THETA])
    return np.einsum("nij,nj->ni", mat, states[:, RATE_B])
