"""The scenario file schema (TOML), validated with pydantic.

This schema is a public contract: it is documented in docs/scenarios.md. Every table rejects
unknown keys; every number has a range. Defaults are the paper's values (Tables I-IV), except
the few keys that the top-level ``preset`` sets (see presets.py).
"""

from __future__ import annotations

import re
from enum import Enum
from typing import Annotated, Optional

from pydantic import Field, field_validator, model_validator

from .base import NonNeg, PosFloat, Strict, Vec3
from .deadlock import DeadlockConfig
from .presets import Preset
from .references import (  # noqa: F401  (part of this module's public names)
    REFERENCE_TYPES,
    HoverReference,
    LemniscateReference,
    LineReference,
    ReferenceConfig,
    SpiralReference,
    WaypointsReference,
)


class SolverKind(str, Enum):
    """How the MPC problems are solved."""

    DAQP = "daqp"  #: keep-out rows linearised, convex QPs solved by DAQP (default)
    SLSQP = "slsqp"  #: SciPy SLSQP (the paper's SQP family): with keep-outs, the nonconvex OCP with true distances


class Formulation(str, Enum):
    """Which collision/obstacle avoidance constraints the planar MPC uses."""

    PAPER = "paper"  #: eqs. (20)-(21): keep-out rows against the neighbours' k-1 plans, with slack
    SAFE = "safe"  #: separating planes both agents agree on, tightened; see coordination/avoidance


class IntegratorKind(str, Enum):
    RK45 = "rk45"
    RK4 = "rk4"


class VehicleConfig(Strict):
    """Table I. mass m (kg), arm length l (m), safe radius r_ag (m), inertia (kg m^2), g (m/s^2)."""

    mass: PosFloat = 1.0
    arm_length: PosFloat = 0.24
    radius: PosFloat = 0.3
    inertia: tuple[PosFloat, PosFloat, PosFloat] = (8e-3, 8e-3, 14.2e-3)
    gravity: PosFloat = 9.81


class AgentConfig(Strict):
    """One quadcopter: its start position [x, y, z] in m (NED), and an optional offset (m):
    this agent tracks the shared reference plus ``offset`` (position p_d(t) + offset, velocity
    unchanged), e.g. to fly in formation. Default [0, 0, 0]: every agent tracks the same point."""

    start: Vec3
    offset: Vec3 = (0.0, 0.0, 0.0)


class ObstacleConfig(Strict):
    """A spherical obstacle of radius r_obs (m), unknown to the agents until sensed.

    ``center`` is its position at t = 0; it moves with the constant inertial ``velocity``
    (m/s, default [0, 0, 0]: static), centre(t) = center + velocity * t. Agents are not told the
    velocity: they predict the motion from what they sense.
    """

    center: Vec3
    radius: PosFloat
    velocity: Vec3 = (0.0, 0.0, 0.0)


class Turbulence(str, Enum):
    """Dryden turbulence intensity (MIL-F-8785C low altitude): sigma_w = 0.1 W20 with the wind
    speed at 20 ft W20 = 15 / 30 / 45 knots for light / moderate / severe."""

    NONE = "none"
    LIGHT = "light"
    MODERATE = "moderate"
    SEVERE = "severe"


class WindConfig(Strict):
    """Wind acting on the plant only; the controllers do not know it (``dynamics/wind.py``).

    mean: steady wind, m/s, inertial (NED) frame. turbulence: Dryden gusts added to the mean,
    independent per agent. drag: linear drag coefficient, N s/m; the plant adds the force
    drag * (wind - v_I). seed: seeds the turbulence noise (same seed, same gusts).
    """

    mean: Vec3 = (0.0, 0.0, 0.0)
    turbulence: Turbulence = Turbulence.NONE
    drag: NonNeg = 0.1
    seed: Annotated[int, Field(ge=0)] = 0


class CommunicationConfig(Strict):
    """Imperfect links between agents (``coordination/transport.py``, LinkModelTransport).

    range: m, agents farther apart than this (at publish time) do not hear each other.
    delay_steps: a plan published at step k arrives at step k + 1 + delay_steps.
    loss: fraction of the messages lost (per message and receiver).
    burst_length: mean length of a loss burst, in messages: 1 (the default) loses each message
        independently with probability ``loss``; b > 1 makes each link a Gilbert-Elliott chain
        whose bursts last b messages on average, losing the same fraction ``loss`` in the long run.
    delay_jitter_steps: each message arrives up to this many control steps later still (drawn
        uniformly from 0..J per message and receiver); each link delivers in step order.
    seed: seeds the losses and the jitter (same seed, same draws).
    """

    range: PosFloat = 1e9
    delay_steps: Annotated[int, Field(ge=0, le=1000)] = 0
    loss: Annotated[float, Field(ge=0, lt=1)] = 0.0
    burst_length: Annotated[float, Field(ge=1, le=1000)] = 1.0
    delay_jitter_steps: Annotated[int, Field(ge=0, le=1000)] = 0
    seed: Annotated[int, Field(ge=0)] = 0

    @model_validator(mode="after")
    def _bursts_possible(self) -> "CommunicationConfig":
        """With bursts, a delivered message must be followed by a loss with a probability <= 1."""
        if self.burst_length > 1 and self.loss > 0 and self.loss / (self.burst_length * (1 - self.loss)) > 1:
            raise ValueError(f"loss {self.loss} cannot be reached with burst_length {self.burst_length}: "
                             f"use burst_length >= loss / (1 - loss) = {self.loss / (1 - self.loss):.3g}")
        return self


class FailureConfig(Strict):
    """Agent ``agent`` (0-based index into [[agents]]) fails at ``time`` (s): from then on it is
    silent (publishes no plan) and holds its position; the others must treat it as an obstacle."""

    agent: Annotated[int, Field(ge=0)]
    time: NonNeg


SAFE_MARGIN = 0.01  # m, eps(1) of the safe formulation's tightening
SAFE_MARGIN_GROWTH = 0.0025  # m per prediction step

#: m per prediction step: the safe formulation's tightening growth sized for Dryden gusts of each
#: level (docs/safety.md, "Gusts"). The controllers do not know the wind: this is a setting for the
#: conditions expected ([avoidance] margin_growth), which the campaign picks for its --turbulence.
GUST_MARGIN_GROWTH = {"none": SAFE_MARGIN_GROWTH, "light": 0.0075, "moderate": 0.0075, "severe": 0.015}


class AvoidanceConfig(Strict):
    """Collision (eq. 20) and obstacle (eq. 21) avoidance.

    detection_range: d_thres, m. formulation: "paper" or "safe". slack_weight: quadratic
    penalty on the keep-out slack; slack_linear_weight: its exact (linear) penalty.
    relinearizations: extra QP passes re-linearising keep-out rows around the new plan.
    margin, margin_growth, margin_growth_steps: tightening
    eps(h) = margin + margin_growth * min(h, margin_growth_steps) (m) added to r_ag on each side
    of a separating plane, and to r_ag + r_obs (defaults of the first two depend on the formulation).
    crossing_rule: safe formulation only: for a pair whose plan ends close in on each other, the
        separating planes turn 5 deg to the right (both agents alike) and the row at h = Hp keeps
        the braking point p + tau v on the agent's side (docs/safety.md, "Crossing traffic").
    braking_rows: safe formulation only: the plan must end where the vehicle can still brake clear
    of every sensed obstacle (terminal braking rows, ``avoidance.braking_planes``).
    """

    detection_range: PosFloat = 3.0
    formulation: Formulation = Formulation.SAFE
    slack_weight: PosFloat = 1e5
    slack_linear_weight: Annotated[float, Field(ge=0)] = 1e5
    relinearizations: Annotated[int, Field(ge=0, le=5)] = 1
    margin: Annotated[float, Field(ge=0, le=1.0)] = None  # type: ignore[assignment]
    margin_growth: Annotated[float, Field(ge=0, le=0.1)] = None  # type: ignore[assignment]
    margin_growth_steps: Annotated[int, Field(ge=0, le=200)] = 25
    braking_rows: bool = True
    crossing_rule: bool = False

    @model_validator(mode="before")
    @classmethod
    def _formulation_defaults(cls, data):
        """margin / margin_growth default to 0 for "paper" (as published) and to
        SAFE_MARGIN / SAFE_MARGIN_GROWTH for "safe"."""
        if isinstance(data, dict):
            data = dict(data)
            margin, growth = tightening_defaults(data.get("formulation", Formulation.SAFE.value))
            if data.get("margin") is None:
                data["margin"] = margin
            if data.get("margin_growth") is None:
                data["margin_growth"] = growth
        return data

    def with_formulation(self, formulation: str) -> dict:
        """This table as data with another formulation; tightening left at its old formulation's
        defaults moves to the new one's (explicitly chosen values are kept)."""
        data = self.model_dump(mode="json")
        if (self.margin, self.margin_growth) == tightening_defaults(self.formulation.value):
            data.pop("margin")
            data.pop("margin_growth")
        data["formulation"] = formulation
        return data


def tightening_defaults(formulation) -> tuple[float, float]:
    """(margin, margin_growth) defaults: zero for "paper" (as published), SAFE_* for "safe"."""
    safe = str(getattr(formulation, "value", formulation)) == Formulation.SAFE.value
    return (SAFE_MARGIN, SAFE_MARGIN_GROWTH) if safe else (0.0, 0.0)


class AltitudeMPCConfig(Strict):
    """Altitude LAMPC, eqs. (8)-(10), Tables II-IV."""

    prediction_horizon: Annotated[int, Field(ge=2, le=200)] = 40  # H_pz
    control_horizon: Annotated[int, Field(ge=1, le=50)] = 3  # H_cz
    q_position: PosFloat = 2.0  # Q1 = q I
    q_velocity: PosFloat = 0.05  # Q2 = q I
    r: PosFloat = 0.01  # R = r I
    delta_bound: PosFloat = 5.0  # |Δf_t| <= 5 N
    thrust_bound: PosFloat = 20.0  # f_t <= 20 N (10f)
    thrust_min: float | None = None  # f_t >= thrust_min, N; None: -thrust_bound as in Table IV
    terminal_constraints: bool = True  # (10g)-(10h), hard with a soft fallback
    terminal_soft_weight: PosFloat = 1e5

    @model_validator(mode="after")
    def _horizons(self) -> "AltitudeMPCConfig":
        if self.control_horizon > self.prediction_horizon:
            raise ValueError("control_horizon must not exceed prediction_horizon")
        if self.thrust_min is not None and not -self.thrust_bound <= self.thrust_min < self.thrust_bound:
            raise ValueError("thrust_min must lie in [-thrust_bound, thrust_bound)")
        return self

    @property
    def thrust_lower(self) -> float:
        return -self.thrust_bound if self.thrust_min is None else self.thrust_min


class PlanarMPCConfig(Strict):
    """X-Y plane LAMPC, eqs. (11)-(18), Tables II-IV."""

    prediction_horizon: Annotated[int, Field(ge=2, le=200)] = 40  # H_pxy
    control_horizon: Annotated[int, Field(ge=1, le=50)] = 6  # H_cxy
    q_position: PosFloat = 1.5
    q_velocity: PosFloat = 0.5
    r: PosFloat = 0.01
    delta_bound: PosFloat = 0.05  # |Δu_x|, |Δu_y| (Table IV; the "safe" preset sets 0.017)
    input_bound: Annotated[float, Field(gt=0, lt=1)] = 0.2  # |u_x|, |u_y|
    plan_consistency: NonNeg = 0.0  # q_c: weight on |P - own previous plan|^2 (not in the paper)
    thrust_compensation: bool = False  # decide u in hover-thrust units, apply u m g / f_t (preset)
    attitude_lag: Annotated[float, Field(ge=0, le=1.0)] = 0.0  # tau, s: tilt lag in the model (preset)
    max_speed: Optional[PosFloat] = None  # v_max, m/s: planned horizontal speed bound (preset; none in the paper)

    @model_validator(mode="after")
    def _horizons(self) -> "PlanarMPCConfig":
        if self.control_horizon > self.prediction_horizon:
            raise ValueError("control_horizon must not exceed prediction_horizon")
        return self


class AttitudeConfig(Strict):
    """Attitude PID, eq. (19), per axis [roll, pitch, yaw]; runs rate_multiple times per MPC step.

    Gains are designed for a natural frequency of 30 rad/s and damping 0.9 on Table I inertias.
    """

    kp: tuple[NonNeg, NonNeg, NonNeg] = (7.2, 7.2, 12.78)
    ki: tuple[NonNeg, NonNeg, NonNeg] = (10.8, 10.8, 19.17)
    kd: tuple[NonNeg, NonNeg, NonNeg] = (0.432, 0.432, 0.767)
    rate_multiple: Annotated[int, Field(ge=1, le=100)] = 5
    integral_limit: PosFloat = 0.5  # |∫e dt| anti-windup clamp, rad s
    torque_limit: PosFloat = 2.0  # |tau| per axis, N m


class SimulationConfig(Strict):
    """integrator: plant integration, "rk45" (ode45, faithful) or "rk4" (fast). solver: "daqp" or "slsqp".
    workers: processes the agents' controllers run in (1: all in the simulator's; results are the
    same for any number, see swarmpc.hosts)."""

    integrator: IntegratorKind = IntegratorKind.RK45
    solver: SolverKind = SolverKind.DAQP
    workers: Annotated[int, Field(ge=1, le=64)] = 1


#: A scenario name: it names the run folder (runs/NAME-time), so it is a safe file name.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
#: How close duration / dt must be to a whole number of steps (relative).
STEP_TOLERANCE = 1e-9


class Scenario(Strict):
    """A complete scenario: what to fly, and how the controllers are tuned."""

    name: str
    description: str = ""
    preset: Preset = Preset.SAFE  # defaults of several tables; applied by loader.parse_scenario
    duration: Annotated[float, Field(gt=0, le=3600)]
    dt: Annotated[float, Field(gt=0, le=1.0)] = 0.02
    vehicle: VehicleConfig = VehicleConfig()
    reference: ReferenceConfig
    agents: Annotated[list[AgentConfig], Field(min_length=1, max_length=1000)]
    obstacles: list[ObstacleConfig] = []
    avoidance: AvoidanceConfig = AvoidanceConfig()
    deadlock: DeadlockConfig = DeadlockConfig()  # the deadlock-resolving detour (off by default)
    altitude_mpc: AltitudeMPCConfig = AltitudeMPCConfig()
    planar_mpc: PlanarMPCConfig = PlanarMPCConfig()
    attitude: AttitudeConfig = AttitudeConfig()
    simulation: SimulationConfig = SimulationConfig()
    wind: WindConfig | None = None  # None: still air
    communication: CommunicationConfig | None = None  # None: ideal links (InProcessTransport)
    failures: list[FailureConfig] = []

    @field_validator("name")
    @classmethod
    def _safe_name(cls, name: str) -> str:
        if not NAME_PATTERN.fullmatch(name):
            shown = name if len(name) <= 40 else name[:40] + "..."
            raise ValueError(f"{shown!r} is not a usable name (it names the run folder); expected 1-64 "
                             "letters, digits, '_', '.' or '-', starting with a letter or digit")
        return name

    @model_validator(mode="after")
    def _steps(self) -> "Scenario":
        if self.dt > self.duration:
            raise ValueError(f"dt = {self.dt} s is longer than duration = {self.duration} s; "
                             "expected dt <= duration")
        ratio = self.duration / self.dt
        if abs(ratio - round(ratio)) > STEP_TOLERANCE * max(1.0, ratio):
            below = int(ratio) * self.dt
            raise ValueError(f"duration = {self.duration} s is not a whole number of steps of dt = {self.dt} s; "
                             f"expected a multiple of dt, e.g. {below:.10g} or {below + self.dt:.10g}")
        return self

    @model_validator(mode="after")
    def _failures(self) -> "Scenario":
        n = len(self.agents)
        first: dict[int, int] = {}
        for f, failure in enumerate(self.failures):
            if failure.agent >= n:
                raise ValueError(
                    f"failures[{f}].agent: {failure.agent} is not an agent of this scenario; "
                    f"expected an index in 0..{n - 1}"
                )
            if failure.agent in first:
                raise ValueError(
                    f"failures[{f}].agent: agent {failure.agent} already fails in failures[{first[failure.agent]}]"
                )
            first[failure.agent] = f
        return self

    @model_validator(mode="after")
    def _geometry(self) -> "Scenario":
        diameter = 2.0 * self.vehicle.radius
        starts = [a.start for a in self.agents]
        for i, pi in enumerate(starts):
            for j in range(i):
                dist = sum((a - b) ** 2 for a, b in zip(pi, starts[j])) ** 0.5
                if dist < diameter:
                    raise ValueError(
                        f"agents[{i}].start is {dist:.3f} m from agents[{j}].start; "
                        f"expected at least 2 * vehicle.radius = {diameter:.3f} m"
                    )
            for m, obs in enumerate(self.obstacles):
                dist = sum((a - b) ** 2 for a, b in zip(pi, obs.center)) ** 0.5
                need = obs.radius + self.vehicle.radius
                if dist < need:
                    raise ValueError(
                        f"agents[{i}].start is inside obstacles[{m}] ({dist:.3f} m from its centre); "
                        f"expected at least radius + vehicle.radius = {need:.3f} m"
                    )
        return self

    @property
    def steps(self) -> int:
        """Number of control steps K; states are recorded at k = 0..K."""
        return int(round(self.duration / self.dt))
