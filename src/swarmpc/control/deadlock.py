"""Deadlock resolution: a detour for an agent stuck short of its goal (``[deadlock]``).

Separating planes built from a stationary plan pair keep an agent on its side of every neighbour
(docs/safety.md): an agent whose goal lies behind two neighbours at rest (on their own goals)
closer together than the far rows' pair distance stays in the pocket between them, since every
point past the gap is outside one of the two half-spaces. Nothing in the rows can change that
without giving up the guarantee, so the resolution changes only what the agent tracks.

An agent counts as stuck when it is farther than ``tolerance`` from its goal, slower than
``rest_speed``, has come no closer than ``progress`` to what it tracks over the last ``patience``
seconds, and has a neighbour within ``neighbour_range``. It then plans a detour: the shortest
way to its goal round discs of radius ``clearance`` about its neighbours' plan ends (a visibility
graph over polygons about the discs), edges on its left lengthened by ``LEFT_COST`` (a right-hand
rule, as the crossing rule's turn), and tracks the detour's waypoints in turn (a hover at each),
then its goal again. If no such way exists or the way is straight, it tracks a point
``clearance`` ahead turned ``FALLBACK_TURN`` to its right. An agent knows its neighbours only from
the plans it received and from its sensor; the same inputs give the same detour (deterministic),
and each agent decides alone (distributed). The avoidance rows are the same whatever it tracks, so
the separation guarantee holds with or without a detour.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from ..scenario.deadlock import DeadlockConfig

#: corners of the polygon about each neighbour's disc (its edges stay outside the disc)
POLYGON_SIDES = 8
#: factor on the length of a detour edge whose end lies left of the agent's line to its goal
LEFT_COST = 1.3
#: rad, turn to the right of the goal direction when no detour round the discs helps
FALLBACK_TURN = np.deg2rad(60.0)
#: m, the planner uses only neighbours within this distance of the segment start-goal
PLANNING_MARGIN = 3.0


def right_of(direction: np.ndarray) -> np.ndarray:
    """The horizontal unit vector to the right of ``direction`` (2,) in NED seen from above
    (north (1, 0) -> east (0, 1))."""
    return np.array([-direction[1], direction[0]])


def _segment_distances(a: np.ndarray, b: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Distance (P, P, M) from every segment a[i] -> b[j] to every centre (M, 2), m."""
    ab = b[None, :, :] - a[:, None, :]  # (P, P, 2)
    ac = centres[None, None, :, :] - a[:, None, None, :]  # (P, 1, M, 2)
    den = np.maximum(np.einsum("ijk,ijk->ij", ab, ab), 1e-12)[..., None]
    t = np.clip(np.einsum("ijmk,ijk->ijm", ac, ab) / den, 0.0, 1.0)
    closest = a[:, None, None, :] + t[..., None] * ab[:, :, None, :]
    return np.linalg.norm(closest - centres[None, None], axis=-1)


def detour(start: np.ndarray, goal: np.ndarray, centres: np.ndarray, clearance: float) -> list[np.ndarray] | None:
    """The waypoints (2,) m after ``start`` of the shortest way to ``goal`` (the last one) that
    keeps out of the discs of radius ``clearance`` m about ``centres`` (M, 2), left edges weighted
    by ``LEFT_COST``; None if there is none. A way may leave a disc that holds the start (and
    enter one that holds the goal) but not go deeper into it."""
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    if len(centres) == 0:
        return [goal]
    angles = 2.0 * np.pi * np.arange(POLYGON_SIDES) / POLYGON_SIDES
    corner = clearance / np.cos(np.pi / POLYGON_SIDES) * 1.01
    nodes = (centres[:, None, :] + corner * np.column_stack((np.cos(angles), np.sin(angles)))[None]).reshape(-1, 2)
    outside = np.all(np.linalg.norm(nodes[:, None] - centres[None], axis=2) >= clearance, axis=1)
    points = np.vstack((start, goal, nodes[outside]))
    # a disc's radius as seen from each point: the clearance, or less for a point inside it
    reach = np.minimum(clearance, np.linalg.norm(points[:, None] - centres[None], axis=2) - 1e-6)  # (P, M)
    allowed = np.minimum(reach[:, None, :], reach[None, :, :])
    free = np.all(_segment_distances(points, points, centres) >= allowed - 1e-9, axis=2)
    length = np.linalg.norm(points[:, None] - points[None], axis=2)
    heading = goal - start
    left = heading[0] * (points[:, 1] - start[1]) - heading[1] * (points[:, 0] - start[0]) < 0.0
    cost = np.where(free, length * np.where(left, LEFT_COST, 1.0)[None, :], np.inf)
    np.fill_diagonal(cost, np.inf)
    return _shortest(points, cost)


def _shortest(points: np.ndarray, cost: np.ndarray) -> list[np.ndarray] | None:
    """Dijkstra from point 0 to point 1 over the dense ``cost`` matrix: the points after 0."""
    n = len(points)
    dist = np.full(n, np.inf)
    dist[0] = 0.0
    prev = np.full(n, -1)
    done = np.zeros(n, dtype=bool)
    while True:
        open_dist = np.where(done, np.inf, dist)
        k = int(np.argmin(open_dist))
        if not np.isfinite(open_dist[k]):
            return None
        if k == 1:
            break
        done[k] = True
        better = dist[k] + cost[k] < dist
        dist[better] = dist[k] + cost[k][better]
        prev[better] = k
    way, k = [], 1
    while k != 0:
        way.append(points[k].copy())
        k = int(prev[k])
    return way[::-1]


class DeadlockResolver:
    """One agent's stuck detector and detour (module docstring); :meth:`reference` once per MPC step."""

    def __init__(self, config: DeadlockConfig) -> None:
        self.config = config
        self.path: list[np.ndarray] = []  # the detour's waypoints still to reach (the goal not among them)
        self.detours = 0  # how many times the agent was stuck and took a detour
        self.yields = 0  # how many times it made room at its goal for a neighbour stuck beside it
        self._pressed_since: float | None = None  # s, since when a resting neighbour is within yield_range
        self._yield_until = -np.inf  # s
        self._yield_point = np.zeros(2)  # m, where it hovers while it yields
        self._since = 0.0  # s, when the current detour was taken
        self._window: deque[tuple[float, float]] = deque()  # (t s, distance to what it tracks m)

    def reference(self, time: float, position: np.ndarray, velocity: np.ndarray, ref_p: np.ndarray,
                  ref_v: np.ndarray, neighbours: np.ndarray, resting: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
        """What to track at t = ``time`` s: ``ref_p``, ``ref_v`` (H, 3) m, m/s as given, or their
        x-y replaced by a hover at the detour's next waypoint. ``position``, ``velocity`` (3,):
        the agent's own; ``neighbours`` (M, 2) m: where its neighbours are (their plans' ends, or
        sensed), ``resting`` (M,) bool: which of them plan to stay where they are (None: unknown,
        all). The goal is the reference's last point."""
        cfg, p, goal = self.config, np.asarray(position[:2], float), np.asarray(ref_p[-1, :2], float)
        if time < self._yield_until:  # making room for a neighbour stuck beside it
            return _hover_at(ref_p, ref_v, self._yield_point)
        if np.hypot(*(p - goal)) <= cfg.tolerance:
            self._clear()
            if self._pressed(time, p, goal, neighbours, resting):
                return _hover_at(ref_p, ref_v, self._yield_point)
            return ref_p, ref_v
        self._pressed_since = None
        self._advance(time, p)
        target = self.path[0] if self.path else goal
        if self._stuck(time, p, target, velocity, neighbours):
            self._take_detour(time, p, goal, neighbours)
            target = self.path[0] if self.path else goal
        if not self.path:
            return ref_p, ref_v
        return _hover_at(ref_p, ref_v, target)

    def _pressed(self, time: float, p: np.ndarray, goal: np.ndarray, neighbours: np.ndarray,
                 resting: np.ndarray | None) -> bool:
        """At its goal: whether a neighbour at rest has stayed within ``yield_range`` for
        ``patience`` seconds (it is stuck there: goals are farther apart); if so, yield: hover
        ``yield_distance`` away from it for ``yield_time`` seconds."""
        cfg = self.config
        if len(neighbours) == 0:
            self._pressed_since = None
            return False
        dist = np.linalg.norm(neighbours - p[None], axis=1)
        if resting is not None:
            dist = np.where(resting, dist, np.inf)
        j = int(np.argmin(dist))
        if not dist[j] < cfg.yield_range:
            self._pressed_since = None
            return False
        if self._pressed_since is None:
            self._pressed_since = time
        if time - self._pressed_since < cfg.patience - 1e-9:
            return False
        away = (p - neighbours[j]) / max(dist[j], 1e-9)
        self._yield_point = goal + cfg.yield_distance * away
        self._yield_until = time + cfg.yield_time
        self._pressed_since = None
        self.yields += 1
        return True

    def _clear(self) -> None:
        self.path = []
        self._window.clear()

    def _advance(self, time: float, p: np.ndarray) -> None:
        """Drop the waypoints reached; give the detour up after ``hold`` seconds."""
        if self.path and time - self._since > self.config.hold:
            self._clear()
        while self.path and np.hypot(*(p - self.path[0])) <= self.config.waypoint_reach:
            self.path.pop(0)
            self._window.clear()  # a new target: progress counts afresh

    def _stuck(self, time: float, p: np.ndarray, target: np.ndarray, velocity: np.ndarray,
               neighbours: np.ndarray) -> bool:
        cfg, window = self.config, self._window
        window.append((time, float(np.hypot(*(p - target)))))
        while window and window[0][0] < time - cfg.patience - 1e-9:
            window.popleft()
        if time - window[0][0] < cfg.patience - 1e-9 or window[0][1] - window[-1][1] >= cfg.progress:
            return False
        if np.hypot(velocity[0], velocity[1]) >= cfg.rest_speed or len(neighbours) == 0:
            return False
        return bool(np.min(np.linalg.norm(neighbours - p[None], axis=1)) < cfg.neighbour_range)

    def _take_detour(self, time: float, p: np.ndarray, goal: np.ndarray, neighbours: np.ndarray) -> None:
        cfg = self.config
        span = np.hypot(*(goal - p))
        near = _near_segment(p, goal, neighbours, span + PLANNING_MARGIN)
        way = None
        for clearance in (cfg.clearance, 0.5 * (cfg.clearance + cfg.waypoint_reach) + 0.15):  # then a narrower gap
            way = detour(p, goal, neighbours[near], clearance)
            if way is not None:
                break
        if way is None or len(way) == 1:  # no way round the discs, or a straight one: step to the right
            heading = (goal - p) / max(span, 1e-9)
            turned = np.cos(FALLBACK_TURN) * heading + np.sin(FALLBACK_TURN) * right_of(heading)
            way = [p + cfg.clearance * turned, goal]
        self.path = [w for w in way[:-1]]
        self.detours += 1
        self._since = time
        self._window.clear()


def _hover_at(ref_p: np.ndarray, ref_v: np.ndarray, point: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The references with x-y a hover at ``point`` (2,) m (z as given)."""
    ref_p, ref_v = ref_p.copy(), ref_v.copy()
    ref_p[:, :2] = point
    ref_v[:, :2] = 0.0
    return ref_p, ref_v


def _near_segment(a: np.ndarray, b: np.ndarray, points: np.ndarray, within: float) -> np.ndarray:
    """Which of ``points`` (M, 2) lie within ``within`` m of the segment a-b (bool (M,))."""
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    return _segment_distances(a[None], b[None], points)[0, 0] <= within
