"""The safe formulation's guarantee, checked on a recorded run: when it holds, and why it failed.

The argument (README, "Why it is safe"). At step k agent i's QP puts its planned position
P_i^k(2) (the first one its moves can change) in a half-space n^T p >= n^T m + r_i + eps(2) of a
plane (n, m) built from the plan pair of step s_ij; agent j, from the pair of step s_ji, puts
P_j^k(2) in -n^T p >= -n^T m + r_j + eps(2). Obstacles: n^T p >= n^T c + r_obs + r_i + eps(2) with
|n| = 1, tangent to the sphere. So the realised centres at t_{k+2} are at least r_i + r_j apart
(and r_i + r_obs from every obstacle centre) whenever, at step k:

    (A) plans:      both agents' rows lie on the same plane (with ideal links both build it from
                    the plans of s = k-1, with a delay d from s = k-1-d; a message lost one way
                    only breaks it),
    (B) feasible:   the near slack of both agents is zero (every row of h <= NEAR_STEPS met) and
                    their x-y MPCs did not hold their inputs (a hold's plan is no solution),
    (C) tracking:   |p_i(t_{k+2}) - P_i^k(2)| <= eps(2) for both agents (the plant followed the
                    plan for two steps to within the tightening; wind and model error break it),
    (D) sensed:     for obstacles, the obstacle was sensed at step k (its motion is predicted at
                    constant velocity, which is exact for the obstacles of this simulator).

The planes are not taken from the controllers' bookkeeping: for every pair within ``CLOSE`` (and
every pair-step a violation points to) this module rebuilds, with NumPy, the plane each agent's
rows should have come from, out of the recorded plans of the step s it says it used: the plans
of both agents at t_{k+h} (extrapolated past their ends with the last velocity and acceleration
held), the unit normal n = (P_i - P_j) / |P_i - P_j|, the point m that splits the segment in the
ratio of the radii, and the offset n^T m + r_i + dev(k-1-s) + eps(h) (dev: the drift bound of a
delayed plan pair). (A) holds when agent i's plane and agent j's are one plane (opposite normals,
a common point); and given (B), agent i's recorded plan must meet its own rows at h = 2..NEAR_STEPS
(and at every h when it used no slack at all; ``unmet_plane_rows``): a plan that does not is a
fault of the controller (the tests require none). A violation whose planes were not met is
still filed by (A)-(D) (with (A)-(C) met it is "unexplained": a flaw in the code) and also
counted in ``violations_after_unmet_planes``.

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
PLANE_TOL = 1e-5  # m: same plane, row met (plans are stored as float32 in a run folder)
LOOKAHEAD = 2  # the first prediction step the moves can change (rows start there)
CLOSE = 1.0  # m: pairs this close count in ``plan_mismatch_steps`` and have their planes rebuilt
NEAR_STEPS = 5  # rows at h <= NEAR_STEPS use the near slack (control/planar.py)
DEVIATION_CAP = 0.3  # m: cap of the drift bound of a delayed plan pair (coordination/avoidance.py)
DEGENERATE = 1e-9  # m: coincident plan points: the normal is (+-1, 0, 0) by index order
HOLD = 2  # SolverLog.planar_fallback of a step whose inputs were held


def tracking_errors(result: "SimulationResult") -> np.ndarray:
    """(K+1, N) |p_i(t_{k+2}) - P_i^k(2)|, m (NaN for the last two steps)."""
    pos = result.positions
    err = np.full(pos.shape[:2], np.nan)
    if pos.shape[0] > LOOKAHEAD:
        err[:-LOOKAHEAD] = np.linalg.norm(pos[LOOKAHEAD:] - result.plans[:-LOOKAHEAD, :, LOOKAHEAD], axis=-1)
    return err


def tightening(result: "SimulationResult", h) -> np.ndarray:
    """eps(h) = margin + growth * min(h, growth_steps), m."""
    av = result.scenario.avoidance
    return av.margin + av.margin_growth * np.minimum(h, av.margin_growth_steps)


def drift_bound(result: "SimulationResult", age) -> np.ndarray:
    """How far a vehicle may have drifted from a plan ``age`` steps old: min(0.5 a_max t^2, cap),
    a_max = |u|_max f_t,max / m (t = age Ts)."""
    sc = result.scenario
    a_max = sc.planar_mpc.input_bound * sc.altitude_mpc.thrust_bound / sc.vehicle.mass
    t = np.asarray(age, dtype=float) * sc.dt
    return np.minimum(0.5 * a_max * t * t, DEVIATION_CAP)


def plan_points(result: "SimulationResult", s: np.ndarray, agent: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(m, 3) row ``rows`` of the plan agent ``agent`` made at step ``s`` (s = -1: the handshake's,
    its start held), past the plan's end extrapolated with its last velocity and acceleration."""
    plans = result.plans
    last = plans.shape[2] - 1
    made = np.maximum(s, 0)
    out = plans[made, agent, np.minimum(rows, last)].astype(float)
    beyond = np.maximum(rows - last, 0).astype(float)[:, None]
    if last >= 2 and np.any(beyond > 0):
        end = plans[made, agent, last].astype(float)
        before = plans[made, agent, last - 1].astype(float)
        v = end - before
        a = v - (before - plans[made, agent, last - 2])
        out = np.where(beyond > 0, end + beyond * v + 0.5 * beyond * (beyond + 1.0) * a, out)
    held = s < 0
    out[held] = result.positions[0, agent[held]]
    return out


def planes(result: "SimulationResult", k: np.ndarray, i: np.ndarray, j: np.ndarray, h: int) -> tuple:
    """The plane agent i's row with j at prediction step h should lie on, at steps ``k``, rebuilt
    from the recorded plans of the step s = plan_steps[k, i, j] (only meaningful where s >= 0):
    unit normal (m, 3) pointing to i's side, a point of the plane (m, 3), and the row's offset (m,)."""
    s = result.plan_steps[k, i, j].astype(np.int64)
    rows = k - s + h
    own, other = plan_points(result, s, i, rows), plan_points(result, s, j, rows)
    diff = own - other
    norm = np.linalg.norm(diff, axis=1)
    fixed = np.zeros_like(diff)
    fixed[:, 0] = np.where(i < j, 1.0, -1.0)
    ok = norm > DEGENERATE
    normal = np.where(ok[:, None], diff / np.where(ok, norm, 1.0)[:, None], fixed)
    radius = result.scenario.vehicle.radius
    point = other + 0.5 * diff  # split in the ratio r_j / (r_i + r_j) of equal radii
    offset = np.einsum("ij,ij->i", normal, point) + radius + drift_bound(result, k - 1 - s) + tightening(result, h)
    return normal, point, offset


def plane_checks(result: "SimulationResult", k: np.ndarray, i: np.ndarray, j: np.ndarray) -> tuple:
    """At pair-steps (k, i, j): whether both agents' rows at h = 2 lie on one plane (A), and (m, 2)
    how many of i's rows with j (h = 2..Hp) its recorded plan P_i^k(h) does not meet, and of j's
    with i: a near row (h <= NEAR_STEPS) counted where the agent's step was feasible (B), a far
    row where it used no slack at all."""
    ps = result.plan_steps
    same = (ps[k, i, j] >= 0) & (ps[k, j, i] >= 0)
    n_i, m_i, _ = planes(result, k, i, j, LOOKAHEAD)
    n_j, m_j, _ = planes(result, k, j, i, LOOKAHEAD)
    same &= np.linalg.norm(n_i + n_j, axis=1) <= PLANE_TOL
    same &= np.abs(np.einsum("ij,ij->i", n_i, m_i - m_j)) <= PLANE_TOL
    near_ok = _feasible(result)
    all_ok = near_ok & (result.solver.planar_slack <= TOL)  # no slack at all: every row met
    unmet = np.zeros((k.size, 2), dtype=np.int64)
    for col, (a, b) in enumerate(((i, j), (j, i))):
        planned = ps[k, a, b] >= 0
        for h in range(LOOKAHEAD, result.plans.shape[2]):
            use = planned & (near_ok[k, a] if h <= NEAR_STEPS else all_ok[k, a])
            normal, _, offset = planes(result, k, a, b, h)
            met = np.einsum("ij,ij->i", normal, result.plans[k, a, h]) - offset >= -PLANE_TOL
            unmet[:, col] += use & ~met
    return same, unmet


def _feasible(result: "SimulationResult") -> np.ndarray:
    log = result.solver
    return (log.planar_near_slack <= TOL) & (log.planar_fallback < HOLD)


def audit(result: "SimulationResult") -> dict:
    """metrics.json "guarantee": conditions (A)-(D) per step and the cause of every violation."""
    sc = result.scenario
    radius = sc.vehicle.radius
    eps2 = float(tightening(result, LOOKAHEAD))
    pos = result.positions
    steps, n = pos.shape[:2]
    err = tracking_errors(result)
    tracked = ~(err > eps2 + TOL)  # NaN (no future) counts as tracked
    feasible = _feasible(result)
    dist = pair_distances(pos)
    iu = np.triu_indices(n, 1)
    close = dist[:, iu[0], iu[1]] < CLOSE  # (K+1, pairs)
    violations = [(t, i, j) for t, i, j in np.argwhere(dist < 2.0 * radius) if i < j]
    # the pair-steps whose planes are rebuilt: close ones, and those two steps before a violation
    ck, cp = np.nonzero(close)
    keys = {(int(k), int(iu[0][p]), int(iu[1][p])) for k, p in zip(ck, cp)}
    keys |= {(int(t) - LOOKAHEAD, int(i), int(j)) for t, i, j in violations if t >= LOOKAHEAD}
    checked = np.array(sorted(keys), dtype=np.int64).reshape(-1, 3)
    same_plane: dict[tuple[int, int, int], bool] = {}
    met: dict[tuple[int, int, int], bool] = {}
    unmet_rows = mismatch = 0
    if result.plan_steps is not None and checked.size:
        same, unmet = plane_checks(result, checked[:, 0], checked[:, 1], checked[:, 2])
        for (k, i, j), s, u in zip(checked.tolist(), same.tolist(), unmet.tolist()):
            same_plane[k, i, j] = s
            met[k, i, j] = sum(u) == 0
            if dist[k, i, j] < CLOSE:
                mismatch += not s
                unmet_rows += sum(u)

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
    unmet_violations = 0
    for t, i, j in violations:
        k = int(t) - LOOKAHEAD
        sep["total"] += 1
        key = (k, int(i), int(j))
        filed = cause(k, (i, j), k >= 0 and same_plane.get(key, False), "plans")
        sep[filed] += 1
        unmet_violations += filed in ("tracking", "unexplained") and not met.get(key, True)
    obs = {"total": 0, "start": 0, "unsensed": 0, "infeasible": 0, "tracking": 0, "unexplained": 0}
    if result.obstacle_radii.size:
        gap = (np.linalg.norm(pos[:, :, None] - result.obstacle_centers[:, None], axis=-1)
               - result.obstacle_radii - radius)
        for t, i, o in np.argwhere(gap < 0.0):
            k = t - LOOKAHEAD
            obs["total"] += 1
            obs[cause(k, (i,), k >= 0 and bool(result.sensed[k, i, o]), "unsensed")] += 1
    return {
        "eps2_m": eps2,
        "max_tracking_error_m": float(np.nanmax(err)) if np.isfinite(err).any() else 0.0,
        "tracking_excess_steps": int(np.sum(~tracked)),
        "near_infeasible_steps": int(np.sum(~feasible)),
        "plan_mismatch_steps": int(mismatch) if result.plan_steps is not None else int(np.sum(close)),
        "planes_checked": int(np.sum(close)) if result.plan_steps is not None else 0,
        "unmet_plane_rows": int(unmet_rows),
        "violations_after_unmet_planes": int(unmet_violations),
        "separation_violations": sep,
        "obstacle_violations": obs,
    }
