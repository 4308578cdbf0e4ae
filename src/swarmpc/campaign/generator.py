"""Random but reproducible campaign scenarios (the ``follow`` kind; ``swap`` and ``transitions``: :mod:`.kinds`).

A trial's scenario depends only on (seed, N, trial): its random numbers come from
``numpy.random.default_rng(SeedSequence([seed, N, trial]))``, so any trial can be regenerated and
re-run alone, and both formulations fly exactly the same trials. ``--duration`` changes only how
long a trial is flown, not its geometry.

Geometry (NED, m; the vehicle radius r_ag is the schema default, 0.3 m):

- **reference**: "line" or "spiral" (the kinds the schema supports), starting at the origin's
  vertical, p_ref(0) = (0, 0, z0) with z0 in [-3, -2] m, horizontal speed in [1.0, 1.8] m/s.
  Line: random heading, vertical rate in [-0.1, 0.1] m/s. Spiral: radius in [3, 6] m, either
  direction, centred so that it passes through p_ref(0), climb rate in [-0.1, 0.1] m/s.
- **starts**: N points in a box of side L = max(2, 1.3 sqrt(N)) m, aligned with the reference's
  initial heading and just behind p_ref(0) (along-track in [-L, 0], across-track in [-L/2, L/2],
  z in [-1, 0]: on or just above the ground), drawn by rejection so that every pair is at least
  ``MIN_SPACING`` = 1 m apart (3D) and at least 2 r_ag + 0.05 m apart in the horizontal plane (the
  planar MPC does the avoiding, so stacked agents would be a trap).
- **obstacles**: 0-3 spheres of radius [0.5, 1.0] m placed on the reference path ahead of the
  swarm: centre = p_ref(t_o) for t_o in [3, 7.5] s, moved sideways by up to 0.5 m and vertically by
  up to 0.3 m; each at least r_obs + r_ag + 1 m from every start *in the horizontal plane*
  (``START_CLEARANCE``; the altitude MPC does not avoid, so an agent must not start under an
  obstacle) and at least r1 + r2 + 4 r_ag from the other obstacles (room for two agents abreast).
  The M times are drawn together (stick breaking, so the gaps hold by construction); a set that
  breaks a rule is redrawn, and after ``PLACEMENT_TRIES`` sets, or if M obstacles do not fit the
  window at this speed, M is lowered by one: trials.csv records the actual count.

- **sensing**: ``[avoidance] detection_range`` from :func:`sensing_range` (a braking condition on
  the reference speed: 3.2-6.7 m for speeds 1.0-1.8 m/s), not the paper's 3 m, which is too short
  to stop at the speeds agents reach while catching up with the reference.
Everything else is the schema's defaults (default preset), except ``[avoidance] formulation``;
the tightening (margin, margin_growth) is left out so each formulation gets its own defaults.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..reference import Reference
from ..scenario import Scenario, parse_scenario
from ..scenario.schema import GUST_MARGIN_GROWTH, LineReference, SpiralReference, VehicleConfig

REFERENCE_KINDS = ("line", "spiral")
FORMULATIONS = ("paper", "safe")
DEFAULT_DURATION = 12.0  # s: the last obstacle (t_o <= 7.5 s on the reference) is passed before the end
MIN_SPACING = 1.0  # m, 3D distance between starts
HORIZONTAL_EXTRA = 0.05  # m, horizontal distance between starts >= 2 r_ag + this
BOX_HEIGHT = 1.0  # m, starts have z in [-BOX_HEIGHT, 0]
SPEED_RANGE = (1.0, 1.8)  # m/s, reference speed (horizontal)
Z0_RANGE = (-3.0, -2.0)  # m, reference start altitude (NED)
VZ_RANGE = (-0.1, 0.1)  # m/s
SPIRAL_RADIUS_RANGE = (3.0, 6.0)  # m
OBSTACLE_COUNT = (0, 3)  # inclusive
OBSTACLE_RADIUS_RANGE = (0.5, 1.0)  # m
OBSTACLE_TIME_RANGE = (3.0, 7.5)  # s, where on the reference an obstacle sits
OBSTACLE_LATERAL = 0.5  # m, max sideways offset from the reference path
OBSTACLE_VERTICAL = 0.3  # m, max vertical offset
START_CLEARANCE = 1.0  # m, horizontal |start - c| >= r_obs + r_ag + this
OBSTACLE_GAP = 4.0  # x r_ag: |c1 - c2| >= r1 + r2 + this * r_ag
PLACEMENT_TRIES = 50
AGENT_RADIUS = VehicleConfig().radius


@dataclass(frozen=True)
class Conditions:
    """Optional disturbances added to every trial: Dryden turbulence with a mean wind of
    ``wind_speed`` m/s in a direction drawn per trial, and imperfect links. Drawn from a random
    stream separate from the geometry, so a trial's geometry does not depend on them."""

    turbulence: str = "none"  # "none" | "light" | "moderate" | "severe"
    wind_speed: float = 0.0  # m/s, horizontal mean wind
    drag: float = 0.1  # N s/m
    delay_steps: int = 0
    loss: float = 0.0
    burst_length: float = 1.0  # mean loss burst, messages (1: independent losses)
    delay_jitter_steps: int = 0  # extra delay up to this many steps per message

    @property
    def windy(self) -> bool:
        return self.turbulence != "none" or self.wind_speed > 0.0

    @property
    def lossy(self) -> bool:
        return self.delay_steps > 0 or self.loss > 0.0 or self.delay_jitter_steps > 0

    def tables(self, seed: int, agents: int, trial: int) -> dict:
        """The [wind] and [communication] tables of a trial (empty without disturbances)."""
        out: dict = {}
        rng = np.random.default_rng(np.random.SeedSequence([seed, agents, trial, 1]))
        if self.windy:
            heading = float(rng.uniform(0.0, 2.0 * np.pi))
            out["wind"] = {
                "mean": [self.wind_speed * np.cos(heading), self.wind_speed * np.sin(heading), 0.0],
                "turbulence": self.turbulence, "drag": self.drag, "seed": int(rng.integers(2**31)),
            }
        if self.lossy:
            out["communication"] = {"range": 1e9, "delay_steps": self.delay_steps, "loss": self.loss,
                                    "burst_length": self.burst_length,
                                    "delay_jitter_steps": self.delay_jitter_steps, "seed": int(rng.integers(2**31))}
        return out


@dataclass(frozen=True)
class TrialSpec:
    """One trial: which formulation flies scenario (seed, agents, trial) for duration seconds."""

    formulation: str
    agents: int
    trial: int
    seed: int
    duration: float = DEFAULT_DURATION
    conditions: Conditions = Conditions()
    overrides: tuple[tuple[str, str, object], ...] = ()  # (table, key, value) set in every trial
    kind: str = "follow"  # what the agents do: "follow", "swap", "transitions" (:mod:`.kinds`)
    crossing_rule: bool = True  # goal kinds, safe formulation: [avoidance] crossing_rule = true

    @property
    def label(self) -> str:
        return f"{self.formulation}-n{self.agents:02d}-t{self.trial:03d}"


def trial_rng(seed: int, agents: int, trial: int) -> np.random.Generator:
    """The random stream of one trial; independent of every other (seed, N, trial)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(agents), int(trial)]))


def box_side(agents: int) -> float:
    return max(2.0, 1.3 * float(np.sqrt(agents)))


def draw_starts(rng: np.random.Generator, agents: int, heading: np.ndarray, radius: float = AGENT_RADIUS
                ) -> np.ndarray:
    """(N, 3) starts by rejection in the box behind the origin along ``heading`` (a horizontal unit
    vector); the box grows by 10 % after every 2000 rejections in a row."""
    side = box_side(agents)
    horizontal = 2.0 * radius + HORIZONTAL_EXTRA
    along = np.array([heading[0], heading[1], 0.0])
    across = np.array([-heading[1], heading[0], 0.0])
    starts: list[np.ndarray] = []
    misses = 0
    while len(starts) < agents:
        a, c, z = rng.uniform(-side, 0.0), rng.uniform(-side / 2, side / 2), rng.uniform(-BOX_HEIGHT, 0.0)
        p = a * along + c * across + np.array([0.0, 0.0, z])
        ok = all(np.linalg.norm(p - q) >= MIN_SPACING and np.linalg.norm(p[:2] - q[:2]) >= horizontal
                 for q in starts)
        if ok:
            starts.append(p)
            misses = 0
        else:
            misses += 1
            if misses >= 2000:
                side *= 1.1
                misses = 0
    return np.array(starts)


def draw_reference(rng: np.random.Generator) -> dict:
    """A reference table starting at (0, 0, z0)."""
    kind = REFERENCE_KINDS[int(rng.integers(len(REFERENCE_KINDS)))]
    speed = float(rng.uniform(*SPEED_RANGE))
    z0 = float(rng.uniform(*Z0_RANGE))
    vz = float(rng.uniform(*VZ_RANGE))
    if kind == "line":
        heading = float(rng.uniform(0.0, 2.0 * np.pi))
        return {"type": "line", "start": [0.0, 0.0, z0],
                "velocity": [speed * np.cos(heading), speed * np.sin(heading), vz]}
    radius = float(rng.uniform(*SPIRAL_RADIUS_RANGE))
    direction = 1.0 if rng.random() < 0.5 else -1.0
    phase = float(rng.uniform(0.0, 2.0 * np.pi))
    return {"type": "spiral", "center": [-radius * np.cos(phase), -radius * np.sin(phase)], "radius": radius,
            "omega": direction * speed / radius, "phase": phase, "z0": z0, "climb_rate": vz}


def _reference_of(table: dict) -> Reference:
    model = LineReference if table["type"] == "line" else SpiralReference
    return Reference(model.model_validate(table))


def initial_heading(reference: dict) -> np.ndarray:
    """Horizontal unit vector of the reference velocity at t = 0."""
    v = _reference_of(reference).velocity(np.array([0.0]))[0, :2]
    return v / np.linalg.norm(v)


def _fits(centres: list[np.ndarray], radii: list[float], starts: np.ndarray, radius: float) -> bool:
    for m, (c, r_obs) in enumerate(zip(centres, radii)):
        if np.min(np.linalg.norm(starts[:, :2] - c[:2], axis=1)) < r_obs + radius + START_CLEARANCE:
            return False
        if any(np.linalg.norm(c - centres[j]) < r_obs + radii[j] + OBSTACLE_GAP * radius for j in range(m)):
            return False
    return True


def draw_obstacles(rng: np.random.Generator, reference: dict, starts: np.ndarray,
                   radius: float = AGENT_RADIUS) -> list[dict]:
    """0-3 spheres on the reference path ahead of the swarm (see the module docstring).

    The M obstacle times are drawn together, uniformly among orderings that leave the required
    gaps along the path (stick breaking: the slack time beyond the gaps is split by a Dirichlet
    draw), then offset sideways and vertically; a set that breaks a rule is redrawn, and after
    ``PLACEMENT_TRIES`` sets M is lowered by one.
    """
    ref = _reference_of(reference)
    t_lo, t_hi = OBSTACLE_TIME_RANGE
    count = int(rng.integers(OBSTACLE_COUNT[0], OBSTACLE_COUNT[1] + 1))
    while count > 0:
        for _try in range(PLACEMENT_TRIES):
            radii = rng.uniform(*OBSTACLE_RADIUS_RANGE, count)
            lateral = rng.uniform(-OBSTACLE_LATERAL, OBSTACLE_LATERAL, count)
            vertical = rng.uniform(-OBSTACLE_VERTICAL, OBSTACLE_VERTICAL, count)
            speed = float(np.hypot(*ref.velocity(np.array([t_lo]))[0, :2]))  # constant for both kinds
            gaps = (radii[:-1] + radii[1:] + OBSTACLE_GAP * radius) / speed  # s between consecutive centres
            free = (t_hi - t_lo) - float(gaps.sum())
            if free < 0.0:
                break
            slack = rng.dirichlet(np.ones(count + 1)) * free
            times = t_lo + np.cumsum(slack[:count] + np.concatenate(([0.0], gaps)))
            p, v = ref.position(times), ref.velocity(times)
            normal = np.column_stack((-v[:, 1], v[:, 0], np.zeros(count)))
            normal /= np.linalg.norm(normal, axis=1, keepdims=True)
            centres = list(p + lateral[:, None] * normal + np.outer(vertical, [0.0, 0.0, 1.0]))
            if _fits(centres, list(radii), starts, radius):
                return [{"center": [float(x) for x in c], "radius": float(r)} for c, r in zip(centres, radii)]
        count -= 1
    return []


def scenario_data(seed: int, agents: int, trial: int, duration: float = DEFAULT_DURATION,
                  formulation: str = "safe", conditions: Conditions = Conditions()) -> dict:
    """The scenario of trial (seed, N, trial) as a TOML-ready dict (tightening left to the defaults)."""
    rng = trial_rng(seed, agents, trial)
    reference = draw_reference(rng)
    starts = draw_starts(rng, agents, initial_heading(reference))
    obstacles = draw_obstacles(rng, reference, starts)
    return {
        "name": f"campaign-s{seed}-n{agents}-t{trial}-{formulation}",
        "description": f"swarmpc campaign: seed {seed}, {agents} agents, trial {trial}, "
                       f"{reference['type']} reference, {len(obstacles)} obstacle(s)",
        "duration": float(duration),
        "reference": reference,
        "agents": [{"start": [float(x) for x in s]} for s in starts],
        "obstacles": obstacles,
        "avoidance": {"formulation": formulation, "detection_range": sensing_range(reference)},
        **conditions.tables(seed, agents, trial),
    }


#: Braking model behind the campaign's sensing range (see :func:`sensing_range`).
CATCH_UP_FACTOR = 2.0  # agents start behind the reference and close in at up to ~2x its speed
BRAKING = 1.5  # m/s^2, horizontal deceleration the bounds allow (0.2 g at hover thrust, less at the floor)
REACTION = 0.3  # s, before the commanded tilt builds up (|Δu| per step, attitude lag)


def sensing_range(reference: dict, radius: float = AGENT_RADIUS) -> float:
    """d_thres for a trial: far enough to stop before the largest obstacle at the fastest approach,
    r_obs,max + r_ag + v^2 / (2 a) + v t_r with v = CATCH_UP_FACTOR x the reference speed.

    No controller can avoid an obstacle it senses later than that (docs/safety.md, "Where the guarantee
    ends"); with the paper's 3 m the campaign measured obstacle violations that were exactly
    such cases (agents at 3.4 m/s sensing a sphere 1.9 m from contact).
    """
    speed = float(np.hypot(*_reference_of(reference).velocity(np.array([0.0]))[0, :2]))
    v = CATCH_UP_FACTOR * speed
    return float(OBSTACLE_RADIUS_RANGE[1] + radius + v * v / (2.0 * BRAKING) + v * REACTION)


def make_scenario(spec: TrialSpec) -> Scenario:
    """The validated scenario of a trial (raises ScenarioError if the generator broke the schema)."""
    if spec.kind == "follow":
        data = scenario_data(spec.seed, spec.agents, spec.trial, spec.duration, spec.formulation, spec.conditions)
    else:
        from .kinds import goal_scenario_data

        data = goal_scenario_data(spec.kind, spec.seed, spec.agents, spec.trial, spec.duration, spec.formulation,
                                  spec.conditions, spec.crossing_rule)
    if spec.formulation == "safe" and spec.conditions.turbulence != "none":  # the tightening sized for the gusts
        data["avoidance"]["margin_growth"] = GUST_MARGIN_GROWTH[spec.conditions.turbulence]
    for table, key, value in spec.overrides:
        data.setdefault(table, {})[key] = value
    return parse_scenario(data, f"campaign trial {spec.label}")
