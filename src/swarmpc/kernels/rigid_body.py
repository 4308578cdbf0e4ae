"""The rigid body's rotation (eq. 2a) and inertial velocities (eq. 1a), compiled; the NumPy
reference is :mod:`swarmpc.dynamics.rigid_body`, which shares :func:`_rotation_elements`."""

from __future__ import annotations

import numpy as np
from . import jit

from ..dynamics.state import S

_PHI, _THETA, _PSI, _U = int(S.PHI), int(S.THETA), int(S.PSI), int(S.U)


@jit
def _rotations_into(cf, sf, ct, st, cp, sp, rot):
    """rot[n] = the nine elements of :func:`_rotation_elements` of attitude n (the same expressions)."""
    for n in range(rot.shape[0]):
        rot[n, 0, 0], rot[n, 0, 1], rot[n, 0, 2], rot[n, 1, 0], rot[n, 1, 1], rot[n, 1, 2], rot[n, 2, 0], \
            rot[n, 2, 1], rot[n, 2, 2] = _elements_flat(cf[n], sf[n], ct[n], st[n], cp[n], sp[n])


@jit(inline="always")
def _elements_flat(cf, sf, ct, st, cp, sp):
    (a, b, c), (d, e, f), (g, h, i) = _rotation_elements_jit(cf, sf, ct, st, cp, sp)
    return a, b, c, d, e, f, g, h, i


def _rotation_elements(cf, sf, ct, st, cp, sp) -> tuple:
    """The nine elements of R (eq. 2a, ZYX) from the angles' cosines and sines (arrays or scalars)."""
    return (
        (ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp),
        (ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp),
        (-st, sf * ct, cf * ct),
    )


_rotation_elements_jit = jit(inline="always")(_rotation_elements)  # the same source, compiled


@jit
def _inertial_velocities_into(states, out):
    for n in range(states.shape[0]):
        phi, theta, psi = states[n, _PHI], states[n, _THETA], states[n, _PSI]
        (a, b, c), (d, e, f), (g, h, i) = _rotation_elements_jit(np.cos(phi), np.sin(phi), np.cos(theta),
                                                                 np.sin(theta), np.cos(psi), np.sin(psi))
        u, v, w = states[n, _U], states[n, _U + 1], states[n, _U + 2]
        out[n, 0] = a * u + b * v + c * w
        out[n, 1] = d * u + e * v + f * w
        out[n, 2] = g * u + h * v + i * w

