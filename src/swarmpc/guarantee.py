"""The safe formulation's guarantee, checked on a recorded run: when it holds, and why it failed.

The argument (README, "Why it is safe"). At step k agent i's QP puts its planned position
P_i^k(2) (the first one its moves can change) in a half-space n^T p >= n^T m + r_i + eps(2) of a
plane (n, m) built from the plan pair of step s_ij; agent j, from the pair of step s_ji, puts
P_j^k(2) in -n^T p >= -n^T m + r_j + eps(2). Obstacles: n^T p >= n^T c + r_obs + r_i + eps(2) with
|n| = 1, tangent to the sphere. So the realised centres at t_{k+2} are at least r_i + r_j apart
(and r_i + r_obs from every obstacle centre) whenever, at step k:

    (A) plans:      s_ij = s_ji >= 0 (both agents built the same plane; with ideal links s = k-1,
                    with a delay d both use s = k-1-d; a message lost one way only breaks it),
    (B) feasible:   the near slack of both agents is zero (every row of h <= NEAR_STEPS met),
    (C) tracking:   |p_i(t_{k+2}) - P_i^k(2)| <= eps(2) for both agents (the plant followed the
                    plan for two steps to within the tightening; wind and model error break it),
    (D) sensed:     for obstacles, the obstacle was sensed at step k (its motion is predicted at
                    constant velocity, which is exact for the obstacles of this simulator).

This module evaluates (A)-(D) at every step of a run and files every violation of the run under
the first condition that failed two steps before it; a violation with all conditions met would be
a flaw in the argument or the code, and is counted as "unexplained" (the tests require none).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .metrics import pair_distances

if TYPE_CHECKING:
    from .result import SimulationResult

TOL = 1e-6  # m: slack and tracking tolerance
LOOKAHEAD = 2  # the first prediction step the moves can change (rows start there)
CLOSE = 1.0  # m: pairs this close count in ``plan_mismatch_steps``


def tracking_errors(result: "SimulationResult") -> np.ndarray:
    """(K+1, N) |p_i(t_{k+2}) - P_i^k(2)|, m (NaN for the last two steps)."""
    pos = result.positions
    err = np.full(pos.shape[:2], np.nan)
    if pos.shape[0] > LOOKAHEAD:
        err[:-LOOKAHEAD] = np.linalg.norm(pos[LOOKAHEAD:] - result.plans[:-LOOKAHEAD, :, LOOKAHEAD], axis=-1)
    return err


def audit(result: "SimulationResult") -> dict:
    """metrics.json "guarantee": conditions (A)-(D) per step and the cause of every violation."""
    sc = result.scenario
    av, radius = sc.avoidance, sc.vehicle.radius
    eps2 = av.margin + av.margin_growth * min(LOOKAHEAD, av.margin_growth_steps)
    pos = result.positions
    steps, n = pos.shape[:2]
    err = tracking_errors(result)
    tracked = ~(err > eps2 + TOL)  # NaN (no future) counts as tracked
    feasible = result.solver.planar_near_slack <= TOL
    plan_steps = result.plan_steps if result.plan_steps is not None else np.full((steps, n, n), -1)
    same_plane = (plan_steps >= 0) & (plan_steps == np.swapaxes(plan_steps, 1, 2))
    dist = pair_distances(pos)

    def cause(k: int, agents: tuple[int, ...], planned: bool, missing: str) -> str:
        if k < 0:
            return "start"
        if not planned:
            return missing
        if not all(feasible[k, a] for a in agents):
            return "infeasible"
        if not all(tracked[k, a] for a in agents):
            return "tracking"
        return "unexplained"

    sep = {"total": 0, "start": 0, "plans": 0, "infeasible": 0, "tracking": 0, "unexplained": 0}
    for t, i, j in np.argwhere(dist < 2.0 * radius):
        if i < j:
            k = t - LOOKAHEAD
            sep["total"] += 1
            sep[cause(k, (i, j), k >= 0 and bool(same_plane[k, i, j]), "plans")] += 1
    obs = {"total": 0, "start": 0, "unsensed": 0, "infeasible": 0, "tracking": 0, "unexplained": 0}
    if result.obstacle_radii.size:
        gap = (np.linalg.norm(pos[:, :, None] - result.obstacle_centers[:, None], axis=-1)
               - result.obstacle_radii - radius)
        for t, i, o in np.argwhere(gap < 0.0):
            k = t - LOOKAHEAD
            obs["total"] += 1
            obs[cause(k, (i,), k >= 0 and bool(result.sensed[k, i, o]), "unsensed")] += 1
    iu = np.triu_indices(n, 1)
    close = dist[:, iu[0], iu[1]] < CLOSE
    return {
        "eps2_m": float(eps2),
        "max_tracking_error_m": float(np.nanmax(err)) if np.isfinite(err).any() else 0.0,
        "tracking_excess_steps": int(np.sum(~tracked)),
        "near_infeasible_steps": int(np.sum(~feasible)),
        "plan_mismatch_steps": int(np.sum(close & ~same_plane[:, iu[0], iu[1]])),
        "separation_violations": sep,
        "obstacle_violations": obs,
    }
