"""The one-attitude rotation equals, to the bit, the NumPy code it replaces (kept here as the
reference). The planar MPC's compiled QP: tests/test_planar_kernel.py."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc.control.planar import PlanarMPC
from swarmpc.control.qp import DAQPSolver
from swarmpc.coordination.constraints import HalfSpaces, Kind
from swarmpc.dynamics.rigid_body import inertial_velocities, rotation_matrices
from swarmpc.dynamics.vehicle import TABLE_I
from swarmpc.scenario import load_scenario


def rotation_matrices_reference(phi, theta, psi):
    """rotation_matrices as it was (every element an array operation)."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, st = np.cos(theta), np.sin(theta)
    cp, sp = np.cos(psi), np.sin(psi)
    rot = np.empty(np.shape(phi) + (3, 3))
    rot[..., 0, 0] = ct * cp
    rot[..., 0, 1] = sf * st * cp - cf * sp
    rot[..., 0, 2] = cf * st * cp + sf * sp
    rot[..., 1, 0] = ct * sp
    rot[..., 1, 1] = sf * st * sp + cf * cp
    rot[..., 1, 2] = cf * st * sp - sf * cp
    rot[..., 2, 0] = -st
    rot[..., 2, 1] = sf * ct
    rot[..., 2, 2] = cf * ct
    return rot


def test_rotation_matrices_bit_identical():
    """One attitude's products are now computed on scalars (the same IEEE operations)."""
    rng = np.random.default_rng(13)
    for shape in ((1,), (4,), (), (2, 3)):
        for _ in range(300):
            ang = rng.normal(size=(3,) + shape) * rng.choice([0.01, 0.5, 3.0])
            assert np.array_equal(rotation_matrices(*ang), rotation_matrices_reference(*ang))
    for n in (1, 3, 40):
        for _ in range(100):
            state = rng.normal(size=(n, 12)) * rng.choice([0.01, 0.5, 3.0])
            rot = rotation_matrices_reference(state[:, 3], state[:, 4], state[:, 5])
            want = np.einsum("nij,nj->ni", rot, state[:, 6:9])
            # compiled, summed left to right: within an ulp or two of |R| |v_B| of einsum's pairing
            tol = 1e-15 * np.abs(state[:, 6:9]).sum(axis=1, keepdims=True)
            assert np.all(np.abs(inertial_velocities(state) - want) <= tol)
