"""Distances and bounds the tests compute themselves, with plain NumPy, from a run folder's
trajectory.csv or a result's recorded arrays: what the library's safety figures and metrics are
checked against. Nothing here calls swarmpc's metric functions (swarmpc.metrics, swarmpc.guarantee).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def read_trajectory(path: str | Path) -> dict[str, np.ndarray]:
    """trajectory.csv as {column: (K+1, N) array}, the columns named by the file's own header."""
    path = Path(path)
    with path.open(encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    agents = int(data[:, header.index("agent")].max()) + 1
    table = data.reshape(-1, agents, len(header))
    assert (table[:, :, header.index("agent")] == np.arange(agents)).all()  # agent order within a step
    return {name: table[:, :, c] for c, name in enumerate(header)}


def trajectory_positions(traj: dict[str, np.ndarray]) -> np.ndarray:
    """(K+1, N, 3) x, y, z of a :func:`read_trajectory` table."""
    return np.stack([traj["x"], traj["y"], traj["z"]], axis=-1)


def euclidean(d: np.ndarray) -> np.ndarray:
    """|d| over the last axis (of length 3), written out."""
    return np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2)


def closest_pair_per_step(positions: np.ndarray) -> np.ndarray:
    """(K+1,) smallest centre distance over every pair of agents at each step, pair by pair
    (+inf with one agent)."""
    steps, n = positions.shape[:2]
    best = np.full(steps, np.inf)
    for i in range(n):
        for j in range(i + 1, n):
            best = np.minimum(best, euclidean(positions[:, i] - positions[:, j]))
    return best


def pairs_in_contact(positions: np.ndarray, distance: float) -> int:
    """How many (step, pair) have their centres closer than ``distance``."""
    n = positions.shape[1]
    return sum(int(np.sum(euclidean(positions[:, i] - positions[:, j]) < distance))
               for i in range(n) for j in range(i + 1, n))


def obstacle_gap_per_step(positions: np.ndarray, centers: np.ndarray, radii: np.ndarray,
                          agent_radius: float) -> np.ndarray:
    """(K+1,) smallest |p_i - c_o| - r_o - r_ag over agents and obstacles (+inf without obstacles)."""
    best = np.full(positions.shape[0], np.inf)
    for i in range(positions.shape[1]):
        for o in range(radii.size):
            best = np.minimum(best, euclidean(positions[:, i] - centers[:, o]) - radii[o] - agent_radius)
    return best


def _segment_distance(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Distance from the origin to the segments start -> end (both (..., 3))."""
    d = end - start
    dd = np.sum(d * d, axis=-1)
    tau = np.clip(-np.sum(start * d, axis=-1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return euclidean(start + tau[..., None] * d)


def closest_approach_bound(positions: np.ndarray, thrust: np.ndarray, mass: float, dt: float) -> np.ndarray:
    """(K, N, N) a lower bound on each pair's centre distance over the whole interval
    [t_k, t_{k+1}] between two samples, not only at the samples.

    In still air the plant's acceleration is g e_z - (f_k / m) b(t) with b(t) the unit thrust axis
    and f_k held over the interval (the thrust recorded at step k), so the relative acceleration
    of two agents is at most A = (|f_i| + |f_j|) / m whatever their attitudes do between samples
    (gravity cancels). The deviation e(tau) of the relative position from its straight
    interpolation between the samples vanishes at both ends and |e''| <= A, hence
    |e| <= A tau (T - tau) / 2 <= A T^2 / 8: the distance never drops below the distance from the
    origin to the segment between the two sampled relative positions, minus A T^2 / 8."""
    n = positions.shape[1]
    out = np.full((positions.shape[0] - 1, n, n), np.inf)
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            rel = positions[:, i] - positions[:, j]
            accel = (np.abs(thrust[:-1, i]) + np.abs(thrust[:-1, j])) / mass
            out[:, i, j] = _segment_distance(rel[:-1], rel[1:]) - accel * dt * dt / 8.0
    return out


def obstacle_approach_bound(positions: np.ndarray, centers: np.ndarray, radii: np.ndarray, agent_radius: float,
                            thrust: np.ndarray, mass: float, gravity: float, dt: float) -> np.ndarray:
    """(K, N, M) a lower bound on |p_i - c_o| - r_o - r_ag over [t_k, t_{k+1}], for obstacles that
    move at constant velocity (so the relative acceleration is the agent's own, at most
    g + |f_k| / m); as :func:`closest_approach_bound`."""
    n, m = positions.shape[1], radii.size
    out = np.full((positions.shape[0] - 1, n, m), np.inf)
    for i in range(n):
        accel = gravity + np.abs(thrust[:-1, i]) / mass
        for o in range(m):
            rel = positions[:, i] - centers[:, o]
            out[:, i, o] = _segment_distance(rel[:-1], rel[1:]) - accel * dt * dt / 8.0 - radii[o] - agent_radius
    return out
