"""The ``[reference]`` table: the kinds of shared reference trajectory (``reference.py`` evaluates them)."""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import Field, ValidationInfo, field_validator

from .base import NonNeg, PosFloat, Strict, Vec2, Vec3


class LineReference(Strict):
    """p(t) = start + velocity * t."""

    type: Literal["line"]
    start: Vec3
    velocity: Vec3


class SpiralReference(Strict):
    """x = cx + radius cos(omega t + phase), y = cy + radius sin(omega t + phase), z = z0 + climb_rate t."""

    type: Literal["spiral"]
    center: Vec2
    radius: PosFloat
    omega: float = Field(description="rad/s")
    phase: float = 0.0
    z0: float
    climb_rate: float


class HoverReference(Strict):
    """p(t) = position (constant), v(t) = 0."""

    type: Literal["hover"]
    position: Vec3


class LemniscateReference(Strict):
    """A figure eight in the x-y plane at constant z: the lemniscate of Gerono,

    x = cx + size sin(omega t), y = cy + (size / 2) sin(2 omega t), z = cz,

    so it passes through the centre at t = 0 heading +x, spans +-size along x and +-size/2 along
    y, and repeats every 2 pi / omega. The velocity is the exact derivative:
    x' = size omega cos(omega t), y' = size omega cos(2 omega t), z' = 0.
    """

    type: Literal["lemniscate"]
    center: Vec3
    size: PosFloat = Field(description="half-width along x, m")
    omega: float = Field(description="rad/s")


class WaypointsReference(Strict):
    """Pass through points[i] at times[i] (s): a piecewise cubic Hermite curve per axis with
    shape-preserving (PCHIP, Fritsch-Carlson) slopes at the inner points and zero velocity at
    the first and last point, so position and velocity are continuous everywhere, no axis
    overshoots between two points, and the reference holds points[0] before times[0] and
    points[-1] after times[-1].
    """

    type: Literal["waypoints"]
    points: Annotated[list[Vec3], Field(min_length=2, max_length=10000)]
    times: Annotated[list[float], Field(min_length=2, max_length=10000)]

    @field_validator("times")
    @classmethod
    def _increasing(cls, times: list[float], info: ValidationInfo) -> list[float]:
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError("must be strictly increasing")
        points = info.data.get("points")
        if points is not None and len(points) != len(times):
            raise ValueError(f"expected one time per point ({len(points)} points, {len(times)} times)")
        return times


#: The reference types by their ``type`` tag (the discriminated union below, in this order).
REFERENCE_TYPES: dict[str, type[Strict]] = {
    "line": LineReference,
    "spiral": SpiralReference,
    "hover": HoverReference,
    "lemniscate": LemniscateReference,
    "waypoints": WaypointsReference,
}

ReferenceConfig = Annotated[
    Union[LineReference, SpiralReference, HoverReference, LemniscateReference, WaypointsReference],
    Field(discriminator="type"),
]
