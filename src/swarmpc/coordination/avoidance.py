"""Building each agent's avoidance constraints from what it knows: its own state and plan, the
plans it received, and the obstacles it senses.

``paper``: eq. (20) keep-out spheres of radius 2 r_ag around the neighbours' step k-1 predictions,
for h = 1..Hp-1 (the steps their plans cover), and eq. (21) spheres of radius r_ag + r_obs around
each sensed obstacle for h = 1..Hp. The planar MPC linearises them around its previous plan.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..kernels.planes import NO_CROSSING, plane_layout, separating_rows
from ..kernels.spheres import braking_layout, braking_rows, obstacle_rows, per_step_layout, sensed_rows
from .braking import Braking  # noqa: F401 (re-exported)
from .constraints import HalfSpaces, KeepOuts, Kind
from .messages import PairsUsed, PlanMessage  # noqa: F401 (re-exported)
from .window import MAX_PLAN_AGE, PlanHistory, pairs_used
from ..kernels.safe_rows import obstacle_columns, stacked_obstacles
from .sensing import NO_AGENTS, SensedAgent, SensedAgents, SensedObstacle  # noqa: F401 (re-exported)


def neighbour_keepouts(
    step: int, inbox: dict[int, PlanMessage], horizon: int, radius: float, margin: float
) -> KeepOuts:
    """Eq. (20): rows for every neighbour plan, for the horizon steps the plan covers."""
    parts = []
    for msg in inbox.values():
        centers, covered = msg.positions_at(step, horizon)
        steps = np.arange(1, horizon + 1)[covered]
        if not steps.size:
            continue
        parts.append(
            KeepOuts(
                steps,
                centers[covered],
                np.full(steps.size, radius + msg.radius + margin),
                np.full(steps.size, Kind.AGENT, dtype=int),
            )
        )
    return KeepOuts.concat(parts)


def obstacle_keepouts(
    sensed: tuple[SensedObstacle, ...], horizon: int, ts: float, radius: float, margin: float
) -> KeepOuts:
    """Eq. (21): rows for every sensed obstacle at h = 1..Hp (moving ones predicted at constant velocity)."""
    parts = []
    steps = np.arange(1, horizon + 1)
    for obs in sensed:
        centers = obs.center + np.outer(steps * ts, obs.velocity)
        parts.append(
            KeepOuts(
                steps, centers, np.full(horizon, obs.radius + radius + margin),
                np.full(horizon, Kind.OBSTACLE, dtype=int),
            )
        )
    return KeepOuts.concat(parts)


#: The first prediction step with a separating plane (p(1) is fixed by the measured state).
PLANE_FIRST_STEP = 2


@dataclass(frozen=True)
class Tightening:
    """Constraint tightening eps(h) = margin + growth * min(h, growth_steps), m.

    Growing with h leaves the shifted previous plan feasible when the plant deviates a little
    from the prediction model between two steps (robust-MPC-style tightening); capping it keeps
    the far rows from pushing agents further apart than needed.
    """

    margin: float
    growth: float
    growth_steps: int

    def at(self, steps: np.ndarray) -> np.ndarray:
        return self.margin + self.growth * np.minimum(steps, self.growth_steps)


def separating_planes(
    step: int,
    own_history: dict[int, PlanMessage],
    inbox: dict[int, PlanMessage],
    horizon: int,
    tight: Tightening,
    deviation: "DeviationBound",
    first_step: int = PLANE_FIRST_STEP,
    crossing: tuple[float, ...] = NO_CROSSING,
) -> tuple[HalfSpaces, dict[int, int]]:
    """Safe formulation: one plane per neighbour and prediction step that both agents agree on.

    For agents i, j and step h, both take the plans they broadcast at the same earlier step s
    (with ideal links s = k-1), P_i and P_j, at time t_{k+h}; the plane has the unit normal
    n = (P_i - P_j) / |P_i - P_j| and passes through the point that splits the segment in the
    ratio of their radii. Agent i keeps n^T p_i(h) >= n^T m + r_i + eps(h) and agent j, which
    computes the same plane with the opposite normal, keeps -n^T p_j(h) >= -n^T m + r_j + eps(h).
    Adding the two gives n^T (p_i - p_j) >= r_i + r_j + 2 eps(h), hence |p_i - p_j| >= r_i + r_j:
    the predicted trajectories cannot collide whatever each agent decides, because each stays in
    its own half-space. This is the linear safe corridor / buffered-Voronoi idea of
    Park & Kim (RA-L 2022, "Online distributed trajectory planning for quadrotor swarm with
    feasibility guarantee using linear safe corridor") and Zhou et al. (RA-L 2017, "Fast,
    on-line collision avoidance for dynamic vehicles using buffered Voronoi cells").

    With delayed messages (s < k-1) the agent uses its own plan of the same step s from
    ``own_history``; with lost ones it also uses the older plan pairs of the plan window
    (:class:`~.window.PlanWindow`; their rows at h <= 5 only; a plain dict as ``own_history``:
    the inbox's pairs only), so that both agents of a pair meet the
    plane of the newest pair both hold. No margin is added for a pair's age: both meet the same
    plane. Plans older than MAX_PLAN_AGE are not used (the neighbour is sensed instead). Rows
    start at ``first_step``: p(1) is fixed by the measured state (forward Euler), so a row there
    cannot be met by any decision.

    ``crossing``: the crossing-traffic rule (:func:`crossing_rule`; docs/safety.md, "Crossing
    traffic"): normals turned the same way by both agents, and a terminal braking row.

    Returns the planes and the neighbours they cover, {neighbour: step s of the newest plan pair
    used} (a :class:`~.messages.PairsUsed` with the older pairs' mask when there are some;
    ``guarantee.py`` checks that both agents of a pair used one pair s).
    """
    if not inbox or not own_history:
        return HalfSpaces.empty(), {}
    window = own_history.window if isinstance(own_history, PlanHistory) else PlanHistory.of(own_history).window
    others, mine = window.pairs(inbox)
    if not mine.shape[0]:
        return HalfSpaces.empty(), {}
    used, count, normal, offset, lead = separating_rows(
        others, mine, window.me, step, horizon, first_step - 1, MAX_PLAN_AGE, tight_steps(tight, first_step, horizon),
        deviation.ts, crossing,
    )
    steps, kind, source, _ = plane_layout(others, used, first_step, horizon, _NO_IDS)
    return plane_rows((steps, normal, offset, kind, lead, source), pairs_used(others, used, len(inbox)))


_NO_IDS = np.zeros(0, dtype=np.intp)  # no sensed neighbours to check coverage of

#: rad: the crossing-traffic rule's turn of every separating plane's normal about the vertical
CROSSING_TURN = float(np.radians(5.0))


def crossing_rule(braking: "Braking", turn: float = CROSSING_TURN) -> tuple[float, ...]:
    """:func:`separating_planes`' ``crossing``: (cos, sin) of the turn and the braking model
    (deceleration m/s^2, jerk m/s^3, lag s) of the terminal braking row."""
    return (float(np.cos(turn)), float(np.sin(turn)), float(braking.decel), float(braking.jerk), float(braking.lag))


def plane_rows(rows: tuple[np.ndarray, ...], covered: dict[int, int]) -> tuple[HalfSpaces, dict[int, int]]:
    """:func:`separating_planes`' result from the rows of :func:`~.compiled.separating_rows` and
    :func:`~.compiled.plane_layout` (in :class:`HalfSpaces`' field order) and the neighbours
    they cover."""
    if not covered:
        return HalfSpaces.empty(), covered
    return HalfSpaces(*rows), covered


@lru_cache(maxsize=256)
def tight_steps(tight: Tightening, first_step: int, horizon: int) -> np.ndarray:
    """eps(h) for h = first_step..horizon (read-only; computed once per tightening and range)."""
    out = tight.at(np.arange(first_step, horizon + 1))
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class DeviationBound:
    """How far a vehicle can drift from a constant-velocity (or planned) path: 0.5 a_max t^2, m.

    a_max: bound on horizontal acceleration, |u| f_t,max / m (eqs. 14-15 with Table IV bounds).
    cap: the bound is capped (far rows only steer; the near rows carry safety).
    """

    a_max: float
    ts: float
    cap: float = 0.3

    def since(self, steps) -> np.ndarray:
        t = np.asarray(steps, dtype=float) * self.ts
        return np.minimum(0.5 * self.a_max * t * t, self.cap)


def sensed_agent_keepouts(
    sensed: SensedAgents, horizon: int, ts: float, radius: float, tight: Tightening,
    deviation: DeviationBound,
) -> KeepOuts:
    """Neighbours known only from sensing: keep-out spheres around their constant-velocity
    prediction, grown by the distance they can deviate from it (``deviation``) and tightened."""
    n = len(sensed)
    if not n:
        return KeepOuts.empty()
    times, eps, drift = _sensed_layout(horizon, ts, tight, deviation)
    centers = sensed.positions[:, None, :] + times[None, :, None] * sensed.velocities[:, None, :]
    dist = radius + sensed.radius + eps + drift
    steps, kind = _rows_layout(horizon, n, Kind.AGENT)
    return KeepOuts(steps, centers.reshape(n * horizon, 3), np.tile(dist, n), kind)


def sensed_planes(
    sensed: SensedAgents, around: np.ndarray, ts: float, radius: float, tight: Tightening, deviation: DeviationBound,
) -> HalfSpaces:
    """Safe formulation: :func:`sensed_agent_keepouts` linearised around the own previous plan
    ``around`` (Hp, 3) (``constraints.linearize``), in one compiled pass."""
    n = len(sensed)
    if not n:
        return HalfSpaces.empty()
    horizon = around.shape[0]
    times, eps, drift = _sensed_layout(horizon, ts, tight, deviation)
    radii = np.full(n, radius + sensed.radius)
    normal, offset = sensed_rows(sensed.positions, sensed.velocities, radii, times, eps, drift, around)
    step, kind, lead, source = per_step_layout(horizon, sensed.agents, int(Kind.AGENT))
    return HalfSpaces(step, normal, offset, kind, lead, source)


@lru_cache(maxsize=64)
def _sensed_layout(horizon: int, ts: float, tight: Tightening, deviation: DeviationBound) -> tuple[np.ndarray, ...]:
    """h ts, eps(h) and the drift bound at h = 1..horizon (read-only)."""
    steps = np.arange(1, horizon + 1)
    layout = (steps * ts, tight.at(steps), deviation.since(steps))
    for arr in layout:
        arr.setflags(write=False)
    return layout


@lru_cache(maxsize=256)
def _rows_layout(horizon: int, count: int, kind: Kind) -> tuple[np.ndarray, np.ndarray]:
    """Steps 1..horizon tiled ``count`` times and the kind of every row (read-only)."""
    layout = np.tile(np.arange(1, horizon + 1), count), np.full(horizon * count, kind, dtype=int)
    for arr in layout:
        arr.setflags(write=False)
    return layout


def obstacle_planes(
    sensed: tuple[SensedObstacle, ...], around: np.ndarray, ts: float, radius: float, tight: Tightening
) -> HalfSpaces:
    """Safe formulation for obstacles: tangent planes of the (tightened) keep-out spheres seen from
    the own previous plan ``around`` (Hp, 3); each plane excludes the whole sphere."""
    if not sensed:
        return HalfSpaces.empty()
    horizon = around.shape[0]
    centers, velocities, radii, index = obstacle_columns(stacked_obstacles(sensed))
    normal, offset = obstacle_rows(centers, velocities, radii, radius, ts, tight_steps(tight, 1, horizon), around)
    step, kind, lead, source = per_step_layout(horizon, index, int(Kind.OBSTACLE))
    return HalfSpaces(step, normal, offset, kind, lead, source)


#: m: braking segments passing closer than this to an obstacle centre's vertical pass on the left.
CENTRED = 1e-6


def braking_planes(
    sensed: tuple[SensedObstacle, ...], tail: np.ndarray, horizon: int, ts: float, radius: float,
    tight: Tightening, braking: Braking,
) -> HalfSpaces:
    """Terminal rows of the safe formulation: the plan must end where the vehicle can still stop
    clear of every sensed obstacle.

    A horizon of Hp Ts (0.8 s) is shorter than the stopping time from the speeds agents reach
    (~1.5 s from 3 m/s), so plans that are collision-free over the horizon can still run into an
    obstacle just beyond it, and the MPC sees it too late. As in the terminal sets of robust and
    distributed MPC (the "stop in the safe set" condition of Park & Kim, RA-L 2022; braking
    trajectories as the fallback of Robust MADER, Kondo et al., RA-L 2023), the planned
    end point p(Hp) and its braking point p(Hp) + tau v(Hp), tau = d_stop / |v|, must both lie in
    one half-space tangent to the tightened keep-out sphere (below: which one); the half-space is
    convex, so the whole straight braking segment between them does too. ``tail``: (3, 3)
    the last three points of the own previous plan (they give the end speed and acceleration).
    The look-ahead tau is fixed per step, so the row stays linear; it is re-estimated every step.
    The plane is tangent to the sphere at the point nearest to the segment's point closest to the
    centre: a segment passing through the sphere gets a plane along it, which steers sideways.
    The arithmetic is compiled (``kernels.spheres.braking_rows``; the look-ahead as :meth:`Braking.distance`).
    """
    if not sensed:
        return HalfSpaces.empty()
    eps_end = float(tight_steps(tight, horizon, horizon)[0])
    centers, velocities, radii, index = obstacle_columns(stacked_obstacles(sensed))
    tau, normal, offset = braking_rows(np.ascontiguousarray(tail, dtype=float), centers, velocities, radii, radius,
                                       ts, horizon, eps_end, braking.decel, braking.jerk, braking.lag, CENTRED)
    if tau != tau:  # NaN: (nearly) standing, no rows
        return HalfSpaces.empty()
    step, kind, lead, source = braking_layout(index, tau, horizon, int(Kind.BRAKING))
    return HalfSpaces(step, normal, offset, kind, lead, source)
