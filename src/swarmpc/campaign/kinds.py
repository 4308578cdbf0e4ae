"""Campaign kinds: what the agents of a trial are asked to do (``swarmpc campaign --kind``).

- ``follow`` (default): every agent follows one shared moving reference past obstacles
  (:mod:`.generator`); scored on separation, obstacles and the distance to the reference.
- ``swap``: N agents on a circle of radius R = 2 + 0.25 N m (as the built-in ``swap8``
  scenario), each flying to the antipodal point, so every straight path passes near the centre.
- ``transitions``: N random starts and N random goals in a square of side
  L = 1.5 sqrt(N) + 1 m (as Luis et al. 2020, in the horizontal plane), every start pair and
  every goal pair at least 1 m apart.

Both goal kinds fly a ``hover`` reference at the centre, z = ``GOAL_ALTITUDE``; each agent's
``offset`` is its goal relative to the centre, and starts and goals share that altitude (the
planar MPC does the avoiding). There are no obstacles. Their random numbers come from the trial's
own stream (``generator.trial_rng(seed, N, trial)``), so a trial is reproducible from
(seed, N, trial). With the safe formulation the scenarios set ``[avoidance] crossing_rule = true``
and ``[deadlock] enabled = true`` unless the campaign turns them off (``--no-crossing-rule``); the
paper formulation has neither.

Success of a goal trial (:func:`goal_columns`): the minimum distance between any two centres over
the whole run, recomputed from the trajectories, is at least 2 r_ag; no obstacle violation; and
every agent is within ``GOAL_TOLERANCE`` = 0.3 m of its goal at the end. Its arrival time is the
first time from which all agents stay within that tolerance until the end (:func:`arrival_time`).
"""

from __future__ import annotations

import numpy as np

from .generator import AGENT_RADIUS, Conditions, trial_rng

KINDS = ("follow", "swap", "transitions")
GOAL_KINDS = ("swap", "transitions")
#: default simulated seconds per trial, by kind
KIND_DURATION = {"follow": 12.0, "swap": 30.0, "transitions": 30.0}
GOAL_TOLERANCE = 0.3  # m, an agent has arrived within this distance of its goal
GOAL_ALTITUDE = -2.0  # m (NED), the centre's z: the swap8 scenario's altitude

SWAP_RADIUS_BASE = 2.0  # m, R = SWAP_RADIUS_BASE + SWAP_RADIUS_PER_AGENT * N
SWAP_RADIUS_PER_AGENT = 0.25  # m
SWAP_RADIAL_JITTER = 0.15  # m, starts move radially by up to this
SWAP_ANGLE_JITTER = np.deg2rad(2.0)  # rad, and along the circle by up to this angle
START_EXTRA = 0.1  # m, swap starts at least 2 r_ag + this apart (checked)

TRANSITION_SPACING = 1.0  # m, between any two starts and any two goals
TRANSITION_SIDE_BASE = 1.0  # m, L = TRANSITION_SIDE_BASE + TRANSITION_SIDE_PER_ROOT * sqrt(N)
TRANSITION_SIDE_PER_ROOT = 1.5  # m
TRANSITION_REJECTIONS = 2000  # rejections in a row before the square grows by 10 %


class GeometryError(ValueError):
    """A drawn start or goal set that breaks its spacing rule (a generator bug, never a user's input)."""


def swap_radius(agents: int) -> float:
    """R of the swap circle, m."""
    return SWAP_RADIUS_BASE + SWAP_RADIUS_PER_AGENT * agents


def transition_side(agents: int) -> float:
    """L of the transitions square, m."""
    return TRANSITION_SIDE_BASE + TRANSITION_SIDE_PER_ROOT * float(np.sqrt(agents))


def min_pair_distance(points: np.ndarray) -> float:
    """Smallest distance between two rows of ``points`` (M, D), m; inf for fewer than two."""
    if len(points) < 2:
        return float("inf")
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    return float(d[np.triu_indices(len(points), 1)].min())


def check_spacing(points: np.ndarray, minimum: float, what: str) -> None:
    """Raise :class:`GeometryError` if two of ``points`` are closer than ``minimum`` m."""
    closest = min_pair_distance(points)
    if closest < minimum:
        raise GeometryError(f"{what}: two are {closest:.3f} m apart, below {minimum:.3f} m")


def swap_geometry(rng: np.random.Generator, agents: int, radius: float = AGENT_RADIUS
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(starts, goals), each (N, 3) m, centre (0, 0, GOAL_ALTITUDE): nominal points at angles
    phase + 2 pi i / N on the circle (the phase drawn per trial); the starts moved by up to
    ``SWAP_RADIAL_JITTER`` radially and ``SWAP_ANGLE_JITTER`` along the circle; goal i is the
    antipode of agent i's nominal point."""
    big_r = swap_radius(agents)
    phase = float(rng.uniform(0.0, 2.0 * np.pi))
    nominal = phase + 2.0 * np.pi * np.arange(agents) / agents
    angle = nominal + rng.uniform(-SWAP_ANGLE_JITTER, SWAP_ANGLE_JITTER, agents)
    reach = big_r + rng.uniform(-SWAP_RADIAL_JITTER, SWAP_RADIAL_JITTER, agents)
    z = np.full(agents, GOAL_ALTITUDE)
    starts = np.column_stack((reach * np.cos(angle), reach * np.sin(angle), z))
    goals = np.column_stack((-big_r * np.cos(nominal), -big_r * np.sin(nominal), z))
    check_spacing(starts, 2.0 * radius + START_EXTRA, "swap starts")
    check_spacing(goals, 2.0 * radius + START_EXTRA, "swap goals")
    return starts, goals


def _scatter(rng: np.random.Generator, agents: int, side: float) -> np.ndarray:
    """N points (horizontal, m) in the square [-side/2, side/2]^2 by rejection, pairwise at least
    ``TRANSITION_SPACING`` apart; the square grows by 10 % after ``TRANSITION_REJECTIONS``
    rejections in a row."""
    points: list[np.ndarray] = []
    misses = 0
    while len(points) < agents:
        p = rng.uniform(-side / 2, side / 2, 2)
        if all(np.hypot(*(p - q)) >= TRANSITION_SPACING for q in points):
            points.append(p)
            misses = 0
        else:
            misses += 1
            if misses >= TRANSITION_REJECTIONS:
                side *= 1.1
                misses = 0
    return np.array(points).reshape(agents, 2)


def transition_geometry(rng: np.random.Generator, agents: int) -> tuple[np.ndarray, np.ndarray]:
    """(starts, goals), each (N, 3) m: two independent scatters in the square of side
    :func:`transition_side` centred on (0, 0), at z = GOAL_ALTITUDE."""
    side = transition_side(agents)
    z = np.full((agents, 1), GOAL_ALTITUDE)
    starts = np.hstack((_scatter(rng, agents, side), z))
    goals = np.hstack((_scatter(rng, agents, side), z))
    check_spacing(starts, TRANSITION_SPACING, "transition starts")
    check_spacing(goals, TRANSITION_SPACING, "transition goals")
    return starts, goals


GEOMETRY = {"swap": lambda rng, n: swap_geometry(rng, n), "transitions": transition_geometry}


def goal_geometry(kind: str, seed: int, agents: int, trial: int) -> tuple[np.ndarray, np.ndarray]:
    """(starts, goals) of trial (seed, N, trial) of a goal kind, each (N, 3) m."""
    return GEOMETRY[kind](trial_rng(seed, agents, trial), agents)


def goal_scenario_data(kind: str, seed: int, agents: int, trial: int, duration: float, formulation: str,
                       conditions: Conditions = Conditions(), crossing_rule: bool = True) -> dict:
    """The scenario of a goal-kind trial as a TOML-ready dict (tightening left to the defaults)."""
    starts, goals = goal_geometry(kind, seed, agents, trial)
    centre = np.array([0.0, 0.0, GOAL_ALTITUDE])
    avoidance: dict = {"formulation": formulation}
    extra: dict = {}  # the [deadlock] table, when on
    if formulation == "safe" and crossing_rule:
        avoidance["crossing_rule"] = True
        extra["deadlock"] = {"enabled": True}
    size = (f"{swap_radius(agents):.2f} m circle" if kind == "swap"
            else f"{transition_side(agents):.2f} m square")
    return {
        "name": f"campaign-{kind}-s{seed}-n{agents}-t{trial}-{formulation}",
        "description": f"swarmpc campaign --kind {kind}: seed {seed}, {agents} agents, trial {trial}, {size}",
        "duration": float(duration),
        "reference": {"type": "hover", "position": [float(x) for x in centre]},
        "agents": [{"start": [float(x) for x in s], "offset": [float(x) for x in g - centre]}
                   for s, g in zip(starts, goals)],
        "avoidance": avoidance,
        **extra,
        **conditions.tables(seed, agents, trial),
    }


def arrival_time(t: np.ndarray, positions: np.ndarray, goals: np.ndarray, tolerance: float = GOAL_TOLERANCE
                 ) -> float | None:
    """First time t[k] (s) from which every agent stays within ``tolerance`` m of its goal up to
    the last step; None if some agent is farther at the last step. ``positions`` (K+1, N, 3) m,
    ``goals`` (N, 3) m."""
    inside = np.all(np.linalg.norm(positions - goals[None], axis=2) <= tolerance, axis=1)  # (K+1,)
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return float(t[0] if outside.size == 0 else t[outside[-1] + 1])


def min_separation(positions: np.ndarray) -> float:
    """Smallest distance between two agents' centres over all steps, m (positions (K+1, N, 3))."""
    n = positions.shape[1]
    if n < 2:
        return float("inf")
    i, j = np.triu_indices(n, 1)
    return float(np.linalg.norm(positions[:, i] - positions[:, j], axis=2).min())


def goals_of(scenario) -> np.ndarray:
    """(N, 3) goals of a hover scenario: the reference position plus each agent's offset, m."""
    centre = np.asarray(scenario.reference.position, dtype=float)
    return centre[None] + np.array([a.offset for a in scenario.agents], dtype=float)


def goal_columns(result, obstacle_violation_steps: int) -> dict:
    """The goal kinds' trials.csv figures: min_separation (recomputed), arrival_time_s,
    final_goal_error_max (m), agents_arrived (within tolerance at the end), success."""
    sc = result.scenario
    goals = goals_of(sc)
    positions = result.positions
    final = np.linalg.norm(positions[-1] - goals, axis=1)
    separation = min_separation(positions)
    arrival = arrival_time(result.t, positions, goals)
    success = separation >= 2.0 * sc.vehicle.radius and obstacle_violation_steps == 0 and arrival is not None
    return {"min_separation": separation if np.isfinite(separation) else None, "arrival_time_s": arrival,
            "final_goal_error_max": float(final.max()), "agents_arrived": int(np.sum(final <= GOAL_TOLERANCE)),
            "success": bool(success)}
