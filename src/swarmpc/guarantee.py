"""The safe formulation's guarantee, checked on a recorded run: when it holds, and why it failed.

The argument (docs/safety.md). At step k agent i's QP puts its planned position
P_i^k(2) (the first one its moves can change) in a half-space n^T p >= n^T m + r_i + eps(2) of a
plane (n, m) built from the plan pair of step s_ij; agent j, from the pair of step s_ji, puts
P_j^k(2) in -n^T p >= -n^T m + r_j + eps(2). Obstacles: n^T p >= n^T c + r_obs + r_i + eps(2) with
|n| = 1, tangent to the sphere. So the realised centres at t_{k+2} are at least r_i + r_j apart
(and r_i + r_obs from every obstacle centre) whenever, at step k:

    (A) plans:      both agents' rows lie on the same plane: both used the planes of one plan
                    pair s, which the plan window makes so whenever there is a step s with
                    k-1-s <= MAX_PLAN_AGE (15) at which both directions of the pair's exchange
                    arrived (i holds j's plan of s and j holds i's; ideal links: s = k-1, a delay
                    d: s = k-1-d); it fails when every exchange of the last 16 steps was lost
                    at least one way (or is still in flight),
    (B) feasible:   the near slack of both agents is zero (every row of h <= NEAR_STEPS met) and
                    their x-y MPCs did not hold their inputs (a hold's plan is no solution),
    (C) tracking:   |p_i(t_{k+2}) - P_i^k(2)| <= eps(2) for both agents (the plant followed the
                    plan for two steps to within the tightening; wind and model error break it),
    (D) sensed:     for obstacles, the obstacle was sensed at step k (its motion is predicted at
                    constant velocity, which is exact for the obstacles of this simulator).

The planes are not taken from the controllers' bookkeeping: for every pair within ``CLOSE`` (and
every pair-step a violation points to) this module rebuilds, with NumPy, the plane each agent's
rows should have come from, out of the recorded plans of the step s of the newest plan pair
both say they used (``plan_steps`` and the window masks ``plan_windows``; without a common pair,
each one's newest): the plans of both agents at t_{k+h} (extrapolated past their ends with the
last velocity and acceleration held), the unit normal n = (P_i - P_j) / |P_i - P_j|, the point m
that splits the segment in the ratio of the radii, and the offset n^T m + r_i + eps(h); with the
crossing rule the normals of a pair whose plan ends close in (:func:`closing_pairs`) are turned
as the controllers turn them, their terminal braking row at h = Hp is not rebuilt, and every
pair's far rows carry its far gap (:func:`far_gaps`). (A) holds
when agent i's plane and agent j's are one plane (opposite normals, a common point); and given
(B), agent i's recorded plan must meet its own rows at h = 2..NEAR_STEPS (and at every h when it
used no slack at all; ``unmet_plane_rows``): a plan that does not is a fault of the controller
(the tests require none). A violation whose planes were not met is
still filed by (A)-(D) (with (A)-(C) met it is "unexplained": a flaw in the code) and also
counted in ``violations_after_unmet_planes``.

This module evaluates (A)-(D) at every step of a run and files every violation of the run under
the first condition that failed two steps before it; a violation with all conditions met would be
a flaw in the argument or the code, and is counted as "unexplained" (the tests require none).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .coordination.avoidance import CROSSING_TURN
from .coordination.braking import Braking
from .kernels.planes import CLOSING, FAR_GAP_RAMP, LOOKAHEAD_MAX
from .metrics import pair_distances

if TYPE_CHECKING:
    from .result import SimulationResult

TOL = 1e-6  # m: slack and tracking tolerance
PLANE_TOL = 1e-5  # m: same plane, row met (plans are stored as float32 in a run folder)
LOOKAHEAD = 2  # the first prediction step the moves can change (rows start there)
CLOSE = 1.0  # m: pairs this close count in ``plan_mismatch_steps`` and have their planes rebuilt
NEAR_STEPS = 5  # rows at h <= NEAR_STEPS use the near slack (control/planar.py)
WINDOW_LAST_STEP = 5  # an agent's older plan pairs have rows at h <= this only (kernels/planes.py)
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


def plan_points(result: "SimulationResult", s: np.ndarray, agent: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """(m, ..., 3) rows ``rows`` (m, ...) of the plan agent ``agent`` (m,) made at step ``s`` (m,)
    (s = -1: the handshake's, its start held), past the plan's end extrapolated with its last
    velocity and acceleration."""
    last = result.plans.shape[2] - 1
    block = result.plans[np.maximum(s, 0), agent]  # (m, Hp+1, 3): the plans, then rows of them
    index = np.minimum(rows, last).reshape(rows.shape[0], -1)
    out = np.take_along_axis(block, index[..., None], axis=1).astype(float, copy=False).reshape(rows.shape + (3,))
    far = rows > last
    if last >= 2 and far.any():
        which = np.nonzero(far)[0]  # the plans of the rows past their ends
        e = (rows[far] - last).astype(float)[:, None]
        end, before = block[which, last].astype(float), block[which, last - 1].astype(float)
        v = end - before
        a = v - (before - block[which, last - 2])
        out[far] = end + e * v + 0.5 * e * (e + 1.0) * a
    held = s < 0
    if held.any():
        out[held] = result.positions[0, agent[held]].reshape((-1,) + (1,) * (rows.ndim - 1) + (3,))
    return out


def planes(result: "SimulationResult", k: np.ndarray, i: np.ndarray, j: np.ndarray, h,
           plan_steps: np.ndarray | None = None, s: np.ndarray | None = None) -> tuple:
    """The plane agent i's row with j at prediction step(s) h (an int, or (H,) steps) should lie on,
    at steps ``k`` (m,), rebuilt from the recorded plans of the step s (m,) (default
    plan_steps[k, i, j], the newest pair; only meaningful where s >= 0): unit normal (m, [H,] 3)
    pointing to i's side (turned where the crossing rule marks the pair closing), a point of the
    plane (m, [H,] 3), and the row's offset (m, [H]).
    ``plan_steps``: result.plan_steps, if at hand."""
    if s is None:
        ps = result.plan_steps if plan_steps is None else plan_steps
        s = ps[k, i, j]
    s = np.asarray(s).astype(np.int64)
    h = np.asarray(h)
    rows = (k - s).reshape((-1,) + (1,) * h.ndim) + h
    own, other = plan_points(result, s, i, rows), plan_points(result, s, j, rows)
    diff = own - other
    norm = np.sqrt(np.sum(diff * diff, axis=-1))
    ok = (norm > DEGENERATE)[..., None]
    fixed = np.zeros_like(diff)
    fixed[..., 0] = np.where(i < j, 1.0, -1.0).reshape((-1,) + (1,) * h.ndim)
    normal = np.where(ok, diff / np.where(ok, norm[..., None], 1.0), fixed)
    closing = closing_pairs(result, k, s, i, j)
    if closing.any():  # the crossing rule's right-hand turn about the vertical, the same for both agents
        c, t = np.cos(CROSSING_TURN), np.sin(CROSSING_TURN)
        nx, ny = normal[closing, ..., 0], normal[closing, ..., 1]
        normal[closing, ..., 0], normal[closing, ..., 1] = c * nx - t * ny, t * nx + c * ny
    radius = result.scenario.vehicle.radius
    point = other + 0.5 * diff  # split in the ratio r_j / (r_i + r_j) of equal radii
    offset = np.sum(normal * point, axis=-1) + radius + tightening(result, h)
    if result.scenario.avoidance.crossing_rule:  # the far gap of a pair that closes in
        ramp = np.clip(h - WINDOW_LAST_STEP, 0, FAR_GAP_RAMP) / FAR_GAP_RAMP
        offset = offset + far_gaps(result, k, s, i, j).reshape((-1,) + (1,) * h.ndim) * ramp
    return normal, point, offset


def far_gaps(result: "SimulationResult", k: np.ndarray, s: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """(m,) the crossing rule's far gap of the pairs (i, j) at steps ``k`` with the plan pair of
    step ``s``, m: the braking distance (``Braking.distance``, no acceleration) from half the
    pair's closing speed at the plans' ends t_{k+Hp}, 0 for pairs that do not close in (as
    ``kernels.planes._far_gap``)."""
    sc = result.scenario
    braking = Braking.of(sc.planar_mpc, sc.vehicle.gravity, sc.dt)
    end = (k - s) + sc.planar_mpc.prediction_horizon
    rows = end[:, None] + np.arange(-1, 1)
    p_i, p_j = plan_points(result, s, i, rows)[..., :2], plan_points(result, s, j, rows)[..., :2]
    d = p_i[:, 1] - p_j[:, 1]
    dist = np.hypot(d[:, 0], d[:, 1])
    rel = (p_i[:, 1] - p_i[:, 0]) - (p_j[:, 1] - p_j[:, 0])
    closing = -np.sum(d * rel, axis=1) / (np.where(dist > DEGENERATE, dist, 1.0) * sc.dt)
    v = 0.5 * np.where((dist > DEGENERATE) & (closing > 0.0), closing, 0.0)
    return np.where(v > 0.0, braking.distance(v, 0.0), 0.0)


def braking_points(result: "SimulationResult", s: np.ndarray, agent: np.ndarray, end: np.ndarray,
                   braking: Braking) -> tuple:
    """The braking points p + tau v of the plans agent ``agent`` (m,) made at step ``s`` (m,) at
    their rows ``end`` (m,) (v the horizontal velocity over the last step, tau = d_stop / |v|,
    0 below 1 mm/s; as ``kernels.planes._braking_point``): (m, 3) points and (m,) tau, s."""
    ts = result.scenario.dt
    pts = plan_points(result, s, agent, end[:, None] + np.arange(-2, 1))  # (m, 3 rows, 3)
    v, before = (pts[:, 2, :2] - pts[:, 1, :2]) / ts, (pts[:, 1, :2] - pts[:, 0, :2]) / ts
    speed = np.hypot(v[:, 0], v[:, 1])
    moving = speed >= 1e-3
    speed_or_one = np.where(moving, speed, 1.0)
    accel = np.sum((v - before) * v, axis=1) / (ts * speed_or_one)  # along the motion
    tau = np.where(moving, braking.distance(speed, accel) / speed_or_one, 0.0)
    point = pts[:, 2].copy()
    point[:, :2] += tau[:, None] * v
    return point, tau


def closing_pairs(result: "SimulationResult", k: np.ndarray, s: np.ndarray, i: np.ndarray,
                  j: np.ndarray) -> np.ndarray:
    """(m,) whether the crossing rule (``[avoidance] crossing_rule``; docs/safety.md) marks the
    pairs (i, j) at steps ``k`` with the plan pair of step ``s`` as closing in: the braking
    displacements tau v of the two plans' ends at t_{k+Hp} shorten their horizontal gap by more
    than CLOSING, both tau <= LOOKAHEAD_MAX. Such a pair's planes are turned by CROSSING_TURN and
    its row at h = Hp is a terminal braking row. Recomputed from the recorded plans (the kernel's
    ``separating_rows`` decides the same from the messages)."""
    sc = result.scenario
    if not sc.avoidance.crossing_rule:
        return np.zeros(k.shape, dtype=bool)
    braking = Braking.of(sc.planar_mpc, sc.vehicle.gravity, sc.dt)
    end = (k - s) + sc.planar_mpc.prediction_horizon
    (b_i, tau_i), (b_j, tau_j) = braking_points(result, s, i, end, braking), braking_points(result, s, j, end, braking)
    p_i, p_j = plan_points(result, s, i, end[:, None])[:, 0], plan_points(result, s, j, end[:, None])[:, 0]
    gap = (p_i - p_j)[:, :2]
    shrink = np.sum(gap * ((b_i - p_i) - (b_j - p_j))[:, :2], axis=1)
    return (shrink < -CLOSING * np.hypot(gap[:, 0], gap[:, 1])) & (tau_i <= LOOKAHEAD_MAX) & (tau_j <= LOOKAHEAD_MAX)


CHUNK = 20000  # pair-steps rebuilt at a time (memory: CHUNK Hp 3 floats per array)


WINDOW_BITS = 16  # the masks of the plan pairs used are uint16 (MAX_PLAN_AGE + 1 <= 16 pairs)


def common_pairs(k: np.ndarray, i: np.ndarray, j: np.ndarray, plan_steps: np.ndarray,
                 windows: np.ndarray | None) -> np.ndarray:
    """At pair-steps (k, i, j) (m,): the step s of the newest plan pair whose planes both agents
    used (condition (A)), -1 where they used none in common. ``windows``: result.plan_windows
    (None: only the newest pair of each, as recorded without the window)."""
    s_i, s_j = plan_steps[k, i, j].astype(np.int64), plan_steps[k, j, i].astype(np.int64)
    if windows is None:
        return np.where((s_i >= 0) & (s_i == s_j), s_i, -1)
    w_i, w_j = windows[k, i, j].astype(np.int64), windows[k, j, i].astype(np.int64)
    out = np.full(k.shape, -1, dtype=np.int64)
    for d in range(WINDOW_BITS):  # i's pairs, newest first
        cand = s_i - d
        back = s_j - cand
        both = ((w_i >> d) & 1).astype(bool) & (back >= 0) & (back < WINDOW_BITS)
        both &= ((w_j >> np.clip(back, 0, WINDOW_BITS - 1)) & 1).astype(bool)
        out = np.where((out < 0) & both & (s_i >= 0) & (s_j >= 0), cand, out)
    return out


def plane_checks(result: "SimulationResult", k: np.ndarray, i: np.ndarray, j: np.ndarray,
                 plan_steps: np.ndarray | None = None, windows: np.ndarray | None = None) -> tuple:
    """At pair-steps (k, i, j): whether both agents' rows at h = 2 lie on one plane (A): the rows of
    the newest plan pair both used (:func:`common_pairs`), or without one those of their newest
    pairs (plans that held still give one plane from different steps); and (m, 2) how many of
    i's rows with j of that pair (h = 2..Hp, or h <= WINDOW_LAST_STEP for a pair older than i's
    newest) its recorded plan P_i^k(h) does not meet, and of j's with i: a near row
    (h <= NEAR_STEPS) counted where the agent's step was feasible (B), a far row where it used
    no slack at all. ``plan_steps``, ``windows``: result.plan_steps and
    result.plan_windows, if at hand."""
    ps = result.plan_steps if plan_steps is None else plan_steps
    if k.size > CHUNK:
        parts = [plane_checks(result, k[c:c + CHUNK], i[c:c + CHUNK], j[c:c + CHUNK], ps, windows)
                 for c in range(0, k.size, CHUNK)]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    near_ok = _feasible(result)
    all_ok = near_ok & (result.solver.planar_slack <= TOL)  # no slack at all: every row met
    hs = np.arange(LOOKAHEAD, result.plans.shape[2])
    common = common_pairs(k, i, j, ps, windows)
    unmet = np.zeros((k.size, 2), dtype=np.int64)
    at_two = []
    for col, (a, b) in enumerate(((i, j), (j, i))):
        s = np.where(common >= 0, common, ps[k, a, b])
        normal, point, offset = planes(result, k, a, b, hs, s=s)  # (m, H, 3), (m, H, 3), (m, H)
        at_two.append((normal[:, 0], point[:, 0]))  # h = 2
        met = np.sum(normal * result.plans[k, a][:, LOOKAHEAD:], axis=-1) - offset >= -PLANE_TOL
        use = (ps[k, a, b] >= 0)[:, None] & np.where(hs <= NEAR_STEPS, near_ok[k, a][:, None], all_ok[k, a][:, None])
        use &= (s == ps[k, a, b])[:, None] | (hs <= WINDOW_LAST_STEP)  # an older pair: its near rows only
        # with the crossing rule the rows at h = Hp have the braking slack (control/planar.py), which
        # the solver log does not hold, and a closing pair's holds p(Hp) + tau v(Hp) with the MPC's
        # velocity, which the recorded positions do not give: not rebuilt (far rows: no part of (A)-(D))
        if result.scenario.avoidance.crossing_rule:
            use &= hs < hs[-1]
        unmet[:, col] = np.sum(use & ~met, axis=1)
    (n_i, m_i), (n_j, m_j) = at_two
    same = (ps[k, i, j] >= 0) & (ps[k, j, i] >= 0)  # (without a common pair: the newest pairs' planes may still agree)
    same &= np.linalg.norm(n_i + n_j, axis=1) <= PLANE_TOL
    same &= np.abs(np.einsum("ij,ij->i", n_i, m_i - m_j)) <= PLANE_TOL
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
    violations = [(int(t), int(i), int(j)) for t, i, j in np.argwhere(dist < 2.0 * radius) if i < j]
    # the pair-steps whose planes are rebuilt: close ones, and those two steps before a violation
    ck, cp = np.nonzero(close)
    keys = [np.column_stack((ck, iu[0][cp], iu[1][cp]))]
    keys.append(np.array([(t - LOOKAHEAD, i, j) for t, i, j in violations if t >= LOOKAHEAD], dtype=np.int64))
    checked = np.unique(np.concatenate([key.reshape(-1, 3) for key in keys]).astype(np.int64), axis=0)
    code = (checked[:, 0] * n + checked[:, 1]) * n + checked[:, 2]  # sorted (unique sorts rows)
    same = np.zeros(len(checked), dtype=bool)
    unmet = np.zeros((len(checked), 2), dtype=np.int64)
    plan_steps = result.plan_steps  # (made on demand from the sparse record: once)
    if plan_steps is not None and checked.size:
        same, unmet = plane_checks(result, checked[:, 0], checked[:, 1], checked[:, 2], plan_steps,
                                   result.plan_windows)
    is_close = dist[checked[:, 0], checked[:, 1], checked[:, 2]] < CLOSE if checked.size else np.zeros(0, bool)
    mismatch = int(np.sum(is_close & ~same))
    unmet_rows = int(unmet[is_close].sum())

    def lookup(k: int, i: int, j: int) -> tuple[bool, bool]:
        """(same plane, planes met) of a rebuilt pair-step."""
        at = int(np.searchsorted(code, (k * n + i) * n + j))
        return bool(same[at]), bool(unmet[at].sum() == 0)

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
        k = t - LOOKAHEAD
        sep["total"] += 1
        planned, met = lookup(k, i, j) if k >= 0 else (False, True)
        filed = cause(k, (i, j), planned, "plans")
        sep[filed] += 1
        unmet_violations += filed in ("tracking", "unexplained") and not met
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
        "plan_mismatch_steps": mismatch,
        "planes_checked": int(np.sum(close)) if plan_steps is not None else 0,
        "unmet_plane_rows": unmet_rows,
        "violations_after_unmet_planes": int(unmet_violations),
        "separation_violations": sep,
        "obstacle_violations": obs,
    }
