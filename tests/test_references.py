"""Reference trajectories: hover, lemniscate (Gerono), waypoints; vectorised, exact velocities."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc.reference import Reference
from swarmpc.scenario import loads_scenario
from swarmpc.scenario.schema import (
    HoverReference,
    LemniscateReference,
    LineReference,
    SpiralReference,
    WaypointsReference,
)

HOVER = HoverReference(type="hover", position=(1.0, -2.0, -3.0))
LEMNISCATE = LemniscateReference(type="lemniscate", center=(1.0, 2.0, -2.5), size=3.0, omega=0.7)
WAYPOINTS = WaypointsReference(
    type="waypoints",
    points=[(0.0, 0.0, -2.0), (5.0, 1.0, -2.5), (5.0, 5.0, -3.0), (0.0, 5.0, -3.0), (1.0, 2.0, -1.0)],
    times=[1.0, 4.0, 6.5, 10.0, 12.0],
)
ALL = {
    "line": LineReference(type="line", start=(2.0, 2.0, -2.0), velocity=(1.5, 0.7, -0.1)),
    "spiral": SpiralReference(type="spiral", center=(0.0, 0.0), radius=5.0, omega=0.5, z0=-1.0, climb_rate=-0.1),
    "hover": HOVER,
    "lemniscate": LEMNISCATE,
    "waypoints": WAYPOINTS,
}


def numeric_velocity(ref: Reference, t: np.ndarray, h: float = 1e-6) -> np.ndarray:
    return (ref.position(t + h) - ref.position(t - h)) / (2 * h)


@pytest.mark.parametrize("name", list(ALL))
def test_shapes_are_vectorised(name):
    ref = Reference(ALL[name])
    t = np.linspace(-1.0, 15.0, 37)
    assert ref.position(t).shape == (37, 3) and ref.velocity(t).shape == (37, 3)
    assert ref.position(2.0).shape == (1, 3) and ref.velocity(2.0).shape == (1, 3)
    np.testing.assert_array_equal(ref.position(t)[5], ref.position(t[5])[0])
    np.testing.assert_array_equal(ref.velocity(t)[5], ref.velocity(t[5])[0])


@pytest.mark.parametrize("name", list(ALL))
def test_velocity_is_the_derivative_of_position(name):
    ref = Reference(ALL[name])
    t = np.linspace(-0.7, 14.3, 301)  # includes the waypoint ends and the holds
    np.testing.assert_allclose(ref.velocity(t), numeric_velocity(ref, t), atol=1e-5)  # O(h) at kinks of acceleration


@pytest.mark.parametrize("name", list(ALL))
def test_offset_shifts_position_only(name):
    base = Reference(ALL[name])
    moved = Reference(ALL[name], offset=(0.5, -1.0, 0.25))
    t = np.linspace(0.0, 10.0, 11)
    np.testing.assert_allclose(moved.position(t) - base.position(t), np.tile([0.5, -1.0, 0.25], (11, 1)), atol=1e-12)
    np.testing.assert_array_equal(moved.velocity(t), base.velocity(t))
    assert base.with_offset((0.5, -1.0, 0.25)) == moved


def test_hover_is_a_fixed_point():
    ref = Reference(HOVER)
    t = np.linspace(0.0, 100.0, 7)
    np.testing.assert_array_equal(ref.position(t), np.tile([1.0, -2.0, -3.0], (7, 1)))
    np.testing.assert_array_equal(ref.velocity(t), np.zeros((7, 3)))


def test_lemniscate_is_geronos_figure_eight():
    ref = Reference(LEMNISCATE)
    c, a, w = np.array(LEMNISCATE.center), LEMNISCATE.size, LEMNISCATE.omega
    t = np.linspace(0.0, 2 * np.pi / w, 400)
    p = ref.position(t)
    x, y = (p[:, 0] - c[0]) / a, (p[:, 1] - c[1]) / a
    np.testing.assert_allclose(x**4, x**2 - y**2, atol=1e-12)  # Gerono: x^4 = x^2 - y^2
    np.testing.assert_allclose(p[:, 2], c[2], atol=0)
    np.testing.assert_allclose(p[0], c, atol=1e-12)  # through the centre at t = 0, heading +x
    v0 = ref.velocity(0.0)[0]
    np.testing.assert_allclose(v0, [a * w, a * w, 0.0], atol=1e-12)
    assert p[:, 0].max() == pytest.approx(c[0] + a, abs=1e-3) and p[:, 0].min() == pytest.approx(c[0] - a, abs=1e-3)
    assert p[:, 1].max() == pytest.approx(c[1] + a / 2, abs=1e-3)
    period = 2 * np.pi / w
    np.testing.assert_allclose(ref.position(t + period), p, atol=1e-9)
    # crosses itself at the centre twice per period (t = 0 and t = T/2) with different headings
    np.testing.assert_allclose(ref.position(period / 2)[0], c, atol=1e-12)
    v_half = ref.velocity(period / 2)[0]
    assert v_half[0] == pytest.approx(-a * w) and v_half[1] == pytest.approx(a * w)


def test_waypoints_pass_through_points_at_their_times():
    ref = Reference(WAYPOINTS)
    np.testing.assert_allclose(ref.position(np.array(WAYPOINTS.times)), np.array(WAYPOINTS.points), atol=1e-12)


def test_waypoints_hold_first_and_last_point_with_continuous_velocity():
    ref = Reference(WAYPOINTS)
    first, last = np.array(WAYPOINTS.points[0]), np.array(WAYPOINTS.points[-1])
    t0, t1 = WAYPOINTS.times[0], WAYPOINTS.times[-1]
    before, after = np.linspace(-5.0, t0, 9), np.linspace(t1, t1 + 50.0, 9)
    np.testing.assert_allclose(ref.position(before), np.tile(first, (9, 1)), atol=1e-12)
    np.testing.assert_allclose(ref.position(after), np.tile(last, (9, 1)), atol=1e-12)
    np.testing.assert_array_equal(ref.velocity(before), 0.0)
    np.testing.assert_array_equal(ref.velocity(after), 0.0)
    # continuous velocity: left and right limits agree at every knot and at both ends
    eps = 1e-7
    for tk in WAYPOINTS.times:
        np.testing.assert_allclose(ref.velocity(tk - eps), ref.velocity(tk + eps), atol=1e-5)
    # and it moves in between
    assert np.linalg.norm(ref.velocity(5.0)) > 0.1


def test_waypoints_do_not_overshoot_between_points():
    """PCHIP slopes: each axis stays within the range of its two neighbouring points."""
    ref = Reference(WAYPOINTS)
    pts, times = np.array(WAYPOINTS.points), WAYPOINTS.times
    for k in range(len(times) - 1):
        t = np.linspace(times[k], times[k + 1], 200)
        p = ref.position(t)
        lo, hi = np.minimum(pts[k], pts[k + 1]), np.maximum(pts[k], pts[k + 1])
        assert np.all(p >= lo - 1e-12) and np.all(p <= hi + 1e-12)


def test_two_waypoints_are_a_smooth_step():
    ref = Reference(WaypointsReference(type="waypoints", points=[(0.0, 0.0, 0.0), (2.0, -4.0, 1.0)], times=[0.0, 2.0]))
    np.testing.assert_allclose(ref.position(1.0)[0], [1.0, -2.0, 0.5], atol=1e-12)  # symmetric
    np.testing.assert_allclose(ref.velocity(1.0)[0], [1.5, -3.0, 0.75], atol=1e-12)  # 1.5 x mean speed


def test_new_references_load_from_toml():
    head = 'name = "t"\nduration = 1.0\n[[agents]]\nstart = [0.0, 0.0, 0.0]\noffset = [1.0, 0.0, 0.0]\n'
    sc = loads_scenario(head + '[reference]\ntype = "waypoints"\npoints = [[0, 0, -1], [1, 1, -2]]\ntimes = [0, 1]\n')
    assert isinstance(sc.reference, WaypointsReference)
    assert sc.reference.points == [(0.0, 0.0, -1.0), (1.0, 1.0, -2.0)] and sc.reference.times == [0.0, 1.0]
    assert sc.agents[0].offset == (1.0, 0.0, 0.0)
    sc = loads_scenario(head + '[reference]\ntype = "lemniscate"\ncenter = [0, 0, -2]\nsize = 2\nomega = 0.5\n')
    assert isinstance(sc.reference, LemniscateReference)
    sc = loads_scenario(head + '[reference]\ntype = "hover"\nposition = [0, 0, -2]\n')
    assert isinstance(sc.reference, HoverReference) and Reference(sc.reference).position(3.0)[0, 2] == -2.0
