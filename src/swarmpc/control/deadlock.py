"""Deadlock resolution: a detour for an agent stuck short of its goal (``[deadlock]``).

Separating planes built from a stationary plan pair keep an agent on its side of every neighbour
(docs/safety.md): an agent whose goal lies behind two neighbours at rest (on their own goals)
closer together than the far rows' pair distance stays in the pocket between them, since every
point past the gap is outside one of the two half-spaces. Nothing in the rows can change that
without giving up the guarantee, so the resolution changes only what the agent tracks.

The first response is the neighbours': an agent at its goal with a neighbour at rest within
``yield_range`` (closer than two goals are apart: that neighbour is stuck there) for ``patience``
seconds hovers ``yield_distance`` from its goal, away from it (or turned to a point clear of its
other neighbours, so that no one else is pressed on and yields in turn), for ``yield_time``
seconds, which opens the gap. An agent counts as stuck when it is farther than ``tolerance`` from its goal,
slower than ``rest_speed``, its way still to go has shrunk by less than ``progress`` over the last
``detour_patience`` seconds (longer than ``patience``: the yields come first), and a neighbour is
within ``neighbour_range``. It then plans a detour: the shortest way to its goal round discs of
radius ``clearance`` about its neighbours' plan ends (a visibility graph over polygons about the
discs), edges on its left lengthened by ``LEFT_COST`` (a right-hand rule, as the crossing rule's
turn), not taken if it is more than ``max_extra`` longer than the straight line (it would lead
the agent far from its goal). It tracks a hover at the point ``lookahead`` along the detour past
its own projection on it (a carrot, which keeps it moving round the corners), then its goal again.
If no short way exists or the way is straight, it steps ``clearance`` ahead turned
``FALLBACK_TURN`` to its right. An agent knows its neighbours only from the plans it received and
from its sensor; the same inputs give the same choice (deterministic), and each agent decides
alone (distributed). The avoidance rows are the same whatever it tracks, so the separation
guarantee holds with or without a detour or a yield.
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
#: rad, the turns from "away from the neighbour" an agent tries for its yield point, in order
YIELD_TURNS = np.deg2rad([0.0, 30.0, -30.0, 60.0, -60.0, 90.0, -90.0])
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
    """One agent's stuck detector, yield and detour (module docstring); :meth:`reference` once per MPC step."""

    def __init__(self, config: DeadlockConfig) -> None:
        self.config = config
        self.path: list[np.ndarray] = []  # the detour as a polyline: where it was taken, ..., the goal
        self.detours = 0  # how many times the agent was stuck and took a detour
        self.yields = 0  # how many times it made room at its goal for a neighbour stuck beside it
        self._segment = 0  # the path's segment the agent is on
        self._pressed_since: float | None = None  # s, since when a resting neighbour is within yield_range
        self._yield_until = -np.inf  # s
        self._yield_point = np.zeros(2)  # m, where it hovers while it yields
        self._since = 0.0  # s, when the current detour was taken
        self._window: deque[tuple[float, float]] = deque()  # (t s, way still to go m)

    def reference(self, time: float, position: np.ndarray, velocity: np.ndarray, ref_p: np.ndarray,
                  ref_v: np.ndarray, neighbours: np.ndarray, resting: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
        """What to track at t = ``time`` s: ``ref_p``, ``ref_v`` (H, 3) m, m/s as given, or their
        x-y replaced by a hover at the detour's carrot (or at the yield point). ``position``,
        ``velocity`` (3,): the agent's own; ``neighbours`` (M, 2) m: where its neighbours are
        (their plans' ends, or sensed), ``resting`` (M,) bool: which of them plan to stay where
        they are (None: unknown, all). The goal is the reference's last point."""
        cfg, p, goal = self.config, np.asarray(position[:2], float), np.asarray(ref_p[-1, :2], float)
        if time < self._yield_until:  # making room for a neighbour stuck beside it
            return _hover_at(ref_p, ref_v, self._yield_point)
        if np.hypot(*(p - goal)) <= cfg.tolerance:
            self._clear()
            if self._pressed(time, p, goal, neighbours, resting):
                return _hover_at(ref_p, ref_v, self._yield_point)
            return ref_p, ref_v
        self._pressed_since = None
        if self.path and (time - self._since > cfg.hold or np.linalg.norm(self.path[-1] - goal) > 1e-9):
            self._clear()  # held long enough (or another goal): check the way afresh
        carrot, to_go = self._carrot(p) if self.path else (goal, float(np.hypot(*(p - goal))))
        if self._stuck(time, to_go, velocity, p, neighbours):
            self._take_detour(time, p, goal, neighbours)
            carrot, to_go = self._carrot(p) if self.path else (goal, to_go)
        if not self.path:
            return ref_p, ref_v
        return _hover_at(ref_p, ref_v, carrot)

    def _carrot(self, p: np.ndarray) -> tuple[np.ndarray, float]:
        """The point ``lookahead`` m along the path past the agent's projection on it, and the way
        still to go (m); the path is dropped (the goal tracked again) once the carrot is the goal."""
        path, k = self.path, self._segment
        while True:  # the segment the agent is on: move on once past its end or near it
            a, b = path[k], path[k + 1]
            ab = b - a
            s = float(np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0))
            if k + 2 < len(path) and (s >= 1.0 or np.hypot(*(p - b)) <= self.config.waypoint_reach):
                k += 1
                continue
            break
        self._segment = k
        here = a + s * ab
        ahead = self.config.lookahead
        rest = (1.0 - s) * float(np.hypot(*ab))
        lengths = [float(np.hypot(*(path[i + 1] - path[i]))) for i in range(k + 1, len(path) - 1)]
        to_go = float(np.hypot(*(p - here))) + rest + sum(lengths)
        if rest >= ahead:
            carrot = here + ahead / max(rest, 1e-12) * (b - here)
        else:
            carrot, ahead = path[-1], ahead - rest
            for i, length in enumerate(lengths, start=k + 1):
                if length >= ahead:
                    carrot = path[i] + ahead / length * (path[i + 1] - path[i])
                    break
                ahead -= length
        if np.hypot(*(carrot - path[-1])) < 1e-9:
            self.path = []
        return carrot, to_go

    def _pressed(self, time: float, p: np.ndarray, goal: np.ndarray, neighbours: np.ndarray,
                 resting: np.ndarray | None) -> bool:
        """At its goal: whether a neighbour at rest has stayed within ``yield_range`` for
        ``patience`` seconds (it is stuck there: goals are farther apart); if so, yield: hover
        ``yield_distance`` away from it (:func:`_yield_point`) for ``yield_time`` seconds."""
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
        self._yield_point = _yield_point(goal, p, neighbours, j, cfg.yield_distance, cfg.clearance)
        self._yield_until = time + cfg.yield_time
        self._pressed_since = None
        self.yields += 1
        return True

    def _clear(self) -> None:
        self.path = []
        self._segment = 0
        self._window.clear()

    def _stuck(self, time: float, to_go: float, velocity: np.ndarray, p: np.ndarray, neighbours: np.ndarray) -> bool:
        """Whether the way still to go has shrunk by less than ``progress`` over the last
        ``detour_patience`` seconds, the agent slower than ``rest_speed`` and a neighbour within
        ``neighbour_range`` (the yield of the neighbours it presses on comes first)."""
        cfg, window = self.config, self._window
        window.append((time, to_go))
        while window and window[0][0] < time - cfg.detour_patience - 1e-9:
            window.popleft()
        if time - window[0][0] < cfg.detour_patience - 1e-9 or window[0][1] - to_go >= cfg.progress:
            return False
        if np.hypot(velocity[0], velocity[1]) >= cfg.rest_speed or len(neighbours) == 0:
            return False
        return bool(np.min(np.linalg.norm(neighbours - p[None], axis=1)) < cfg.neighbour_range)

    def _take_detour(self, time: float, p: np.ndarray, goal: np.ndarray, neighbours: np.ndarray) -> None:
        """The shortest way round the neighbours (or narrower gaps), if it is at most ``max_extra``
        m longer than the straight line; else (or if the way is straight) a step ``clearance``
        ahead turned ``FALLBACK_TURN`` to the right, then the goal."""
        cfg = self.config
        span = float(np.hypot(*(goal - p)))
        near = _near_segment(p, goal, neighbours, span + PLANNING_MARGIN)
        way = None
        for clearance in (cfg.clearance, 0.5 * (cfg.clearance + cfg.waypoint_reach) + 0.15):  # then a narrower gap
            way = detour(p, goal, neighbours[near], clearance)
            if way is not None and _length([p] + way) <= span + cfg.max_extra:
                break
            way = None
        if way is None or len(way) == 1:  # no short way round the discs, or a straight one: step to the right
            heading = (goal - p) / max(span, 1e-9)
            turned = np.cos(FALLBACK_TURN) * heading + np.sin(FALLBACK_TURN) * right_of(heading)
            way = [p + cfg.clearance * turned, goal]
        self.path = [p.copy()] + [np.asarray(w, float) for w in way]
        self._segment = 0
        self.detours += 1
        self._since = time
        self._window.clear()


def _yield_point(goal: np.ndarray, p: np.ndarray, neighbours: np.ndarray, j: int, distance: float,
                 clearance: float) -> np.ndarray:
    """Where an agent at ``p`` (2,) m yields to neighbour ``j`` of ``neighbours`` (M, 2) m:
    ``distance`` m from ``goal`` (2,), in the direction away from the neighbour or the one
    nearest it (turned by YIELD_TURNS, right first) whose point is ``clearance`` m clear of the
    other neighbours (so that it presses on no one else, who would yield in turn); if none is,
    the one farthest from them."""
    away = (p - neighbours[j]) / max(float(np.hypot(*(p - neighbours[j]))), 1e-9)
    others = np.delete(neighbours, j, axis=0)
    best, best_gap = goal + distance * away, -np.inf
    for turn in YIELD_TURNS:
        c, s = np.cos(turn), np.sin(turn)
        point = goal + distance * (c * away + s * right_of(away))
        gap = float(np.min(np.linalg.norm(others - point[None], axis=1))) if len(others) else np.inf
        if gap >= clearance:
            return point
        if gap > best_gap + 1e-9:
            best, best_gap = point, gap
    return best


def _length(points: list[np.ndarray]) -> float:
    """Length of the polyline through ``points``, m."""
    return float(sum(np.hypot(*(b - a)) for a, b in zip(points[:-1], points[1:])))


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
