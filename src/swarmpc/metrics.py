"""Figures of merit, computed from recorded arrays only (so they can be recomputed from a run folder).

MSE (Table V): per axis, mean over steps k = 0..K of (p - p_ref)^2 per agent, then averaged
over agents (start transient included). Mean distance: time-average of |p_i - p_ref| per agent.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .result import SimulationResult

#: The paper's Table V.
PAPER_TABLE_V = {
    "case1": {"mse": {"x": 0.884, "y": 0.233, "z": 0.010}, "mean_distance": [0.736, 0.739, 0.748]},
    "case2": {"mse": {"x": 0.576, "y": 0.353, "z": 0.238}, "mean_distance": [1.189, 0.711, 0.821]},
}


def pair_distances(positions: np.ndarray) -> np.ndarray:
    """(K+1, N, N) centre distances for positions (K+1, N, 3); the diagonal is +inf."""
    diff = positions[:, :, None, :] - positions[:, None, :, :]
    dist = np.linalg.norm(diff, axis=-1)
    n = positions.shape[1]
    dist[:, np.arange(n), np.arange(n)] = np.inf
    return dist


def min_separation_per_step(positions: np.ndarray) -> np.ndarray:
    """(K+1,) smallest centre distance over all pairs at each step (inf for one agent)."""
    return pair_distances(positions).min(axis=(1, 2))


def obstacle_clearance_per_step(
    positions: np.ndarray, centers: np.ndarray, radii: np.ndarray, agent_radius: float
) -> np.ndarray:
    """(K+1,) smallest |p - c| - r_obs - r_ag over agents and obstacles (inf without obstacles)."""
    if centers.shape[1] == 0:
        return np.full(positions.shape[0], np.inf)
    dist = np.linalg.norm(positions[:, :, None, :] - centers[:, None, :, :], axis=-1)
    return (dist - radii[None, None, :] - agent_radius).min(axis=(1, 2))


def chatter(setpoint: np.ndarray) -> dict:
    """Per-step change of commanded roll and pitch, deg/step: mean and p99 over agents, steps, axes."""
    if setpoint.shape[0] < 2:
        return {"mean": 0.0, "p99": 0.0}
    step = np.degrees(np.abs(np.diff(setpoint[:, :, :2], axis=0)))
    return {"mean": float(step.mean()), "p99": float(np.percentile(step, 99))}


def _timing(times: np.ndarray) -> dict:
    ms = times.ravel() * 1e3
    return {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99))}


def solver_figures(result: "SimulationResult") -> dict:
    log = result.solver
    solves = int(log.altitude_status.size)
    return {
        "altitude": {
            "solves": solves,
            "terminal_soft_fallbacks": int(np.sum(log.altitude_fallback == 1)),
            "holds": int(np.sum(log.altitude_fallback == 2)),
            **_timing(log.altitude_time),
        },
        "planar": {
            "solves": solves,
            "failures": int(np.sum(log.planar_status != 0)),
            "holds": int(np.sum(log.planar_fallback == 2)),
            "slack_used_steps": int(np.sum(log.planar_slack > 1e-6)),
            "max_slack_m": float(log.planar_slack.max()) if log.planar_slack.size else 0.0,
            "near_slack_used_steps": int(np.sum(log.planar_near_slack > 1e-6)),
            "max_near_slack_m": float(log.planar_near_slack.max()) if log.planar_near_slack.size else 0.0,
            **_timing(log.planar_time),
        },
    }


def compute_metrics(result: "SimulationResult") -> dict:
    """metrics.json content for a result."""
    from .guarantee import audit  # guarantee.py uses this module's distances
    pos, ref = result.positions, result.reference
    err = pos - ref
    radius = result.scenario.vehicle.radius
    sep = min_separation_per_step(pos)
    clearance = obstacle_clearance_per_step(pos, result.obstacle_centers, result.obstacle_radii, radius)
    mse = np.mean(err**2, axis=0).mean(axis=0)  # per axis, averaged over agents
    min_sep = float(sep.min())
    virtual = np.abs(result.virtual)
    return {
        "scenario": result.scenario.name,
        "agents": result.n_agents,
        "steps": int(result.t.size - 1),
        "mse": {"x": float(mse[0]), "y": float(mse[1]), "z": float(mse[2])},
        "mean_distance": [float(v) for v in np.linalg.norm(err, axis=2).mean(axis=0)],
        "min_separation": min_sep if np.isfinite(min_sep) else None,
        "collisions": int(np.sum(sep < 2.0 * radius)),
        "min_obstacle_clearance": float(clearance.min()) if np.isfinite(clearance.min()) else None,
        "obstacle_violations": int(np.sum(clearance < 0.0)),
        "chatter_deg_per_step": chatter(result.setpoint),
        "max_tilt_deg": float(np.degrees(np.abs(result.states[:, :, 3:5]).max())),
        "virtual_saturated_fraction": float(np.mean(virtual >= result.scenario.planar_mpc.input_bound - 1e-9)),
        "wall_time_s": float(result.wall_time_s),
        "solver": solver_figures(result),
        "guarantee": audit(result),
    }
