"""The safe formulation's guarantee, on the real plant (RK45), in the situations that break the
paper's rows: agents driven head-on, agents starting just outside contact, an obstacle sensed late.
Every check is on recorded plant states at every control step, the distances computed by the
tests themselves (tests/independent.py)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc import Simulation
from swarmpc.scenario import loads_scenario

from independent import closest_pair_per_step, obstacle_gap_per_step  # plain NumPy, not swarmpc.metrics


def scenario(agents, reference, extra="", duration=5.0):
    text = f'name = "safety"\nduration = {duration}\n{reference}\n'
    text += "".join(f"[[agents]]\nstart = {list(a)}\n" for a in agents) + extra
    return loads_scenario(text)


HOVER = '[reference]\ntype = "line"\nstart = [0.0, 0.0, -1.0]\nvelocity = [0.0, 0.0, 0.0]'


def run(sc):
    res = Simulation(sc).run()
    return res, 2 * sc.vehicle.radius


@pytest.mark.parametrize("formulation_extra", ["", '[avoidance]\nformulation = "safe"\n'])
def test_head_on_pair_never_touches(formulation_extra):
    sc = scenario([(-2.0, 0.0, -1.0), (2.0, 0.0, -1.0)], HOVER, formulation_extra)
    res, diameter = run(sc)
    sep = closest_pair_per_step(res.positions)
    assert sep.min() >= diameter
    assert sep[-1] < 1.0  # they did come together at the shared point


def test_head_on_paper_rows_are_not_safe():
    """The paper's formulation on the same encounter (documents why "safe" exists)."""
    sc = scenario([(-2.0, 0.0, -1.0), (2.0, 0.0, -1.0)], HOVER, '[avoidance]\nformulation = "paper"\n')
    res, diameter = run(sc)
    assert closest_pair_per_step(res.positions).min() < diameter


def test_agents_starting_one_centimetre_apart_stay_apart():
    ref = '[reference]\ntype = "line"\nstart = [0.3, 0.0, -1.0]\nvelocity = [0.5, 0.2, 0.0]'
    sc = scenario([(0.0, 0.0, -1.0), (0.61, 0.0, -1.0), (0.3, 0.61, -1.0)], ref)
    res, diameter = run(sc)
    assert closest_pair_per_step(res.positions).min() >= diameter


def test_four_agents_converging_on_one_point():
    starts = [(-1.5, 0.0, -1.0), (1.5, 0.0, -1.0), (0.0, -1.5, -1.0), (0.0, 1.5, -1.0)]
    res, diameter = run(scenario(starts, HOVER, duration=6.0))
    assert closest_pair_per_step(res.positions).min() >= diameter


def test_obstacle_sensed_late_is_still_avoided():
    """Sensed 1.5 m from its centre (0.7 m from contact) at 1 m/s: enough to brake and swerve."""
    ref = '[reference]\ntype = "line"\nstart = [0.0, 0.0, -1.0]\nvelocity = [1.0, 0.0, 0.0]'
    extra = '[[obstacles]]\ncenter = [3.0, 0.05, -1.0]\nradius = 0.5\n[avoidance]\ndetection_range = 1.5\n'
    sc = scenario([(0.0, 0.0, -1.0)], ref, extra, duration=6.0)
    res = Simulation(sc).run()
    clearance = obstacle_gap_per_step(
        res.positions, res.obstacle_centers, res.obstacle_radii, sc.vehicle.radius
    )
    assert res.sensed.any()
    first = int(np.flatnonzero(res.sensed[:, 0, 0])[0])
    dist_at_sensing = np.linalg.norm(res.positions[first, 0] - res.obstacle_centers[first, 0])
    assert dist_at_sensing < 1.5
    assert clearance.min() >= 0.0
    assert res.positions[-1, 0, 0] > 4.0  # it got past


def test_thrust_drop_trial_stays_apart():
    """Campaign trial (seed 0, N = 5, trial 2) at |du| <= 0.017: while braking its climb one agent
    sits at the thrust floor, halving its lateral authority, and the plans made at higher thrust
    cannot be flown; before the graded far slack and the braking rows two agents came 0.56 m
    close. Now the default keeps every pair apart, and so does deciding u in hover-thrust units
    (``thrust_compensation``, off by default: docs/design.md), which stays within the input bound."""
    from swarmpc.campaign.generator import scenario_data
    from swarmpc.scenario import parse_scenario

    data = scenario_data(0, 5, 2, 12.0, "safe")
    data["planar_mpc"] = {"delta_bound": 0.017}  # where the campaign found it
    plain = Simulation(parse_scenario(data)).run()
    data["planar_mpc"] = {"delta_bound": 0.017, "thrust_compensation": True}
    compensated = Simulation(parse_scenario(data)).run()
    assert closest_pair_per_step(plain.positions).min() >= 0.6
    assert plain.metrics["guarantee"]["separation_violations"]["total"] == 0
    assert closest_pair_per_step(compensated.positions).min() >= 0.6
    assert np.abs(compensated.virtual).max() <= compensated.scenario.planar_mpc.input_bound + 1e-12


DEAD_AHEAD = """[reference]
type = "line"
start = [2.0, 0.0, -1.0]
velocity = [2.5, 0.0, 0.0]
[[obstacles]]
center = [9.0, 0.0, -1.0]
radius = 1.0
[avoidance]
detection_range = 6.0
"""


@pytest.mark.parametrize("braking", [True, False])
def test_braking_rows_avoid_an_obstacle_dead_ahead(braking):
    """An agent at 3.1 m/s senses a sphere right on its path 6 m ahead: stopping takes ~3.5 m,
    more than the 0.8 s horizon looks ahead (2.5 m), so without the braking rows the plan sees
    the sphere too late and the agent enters it (documents why the rows exist); with them it
    passes beside it, and its planned speed stays within v_max."""
    sc = scenario([(0.0, 0.0, -1.0)], DEAD_AHEAD.replace("[avoidance]", f"[avoidance]\nbraking_rows = {str(braking).lower()}"),
                  duration=6.0)
    res = Simulation(sc).run()
    clearance = obstacle_gap_per_step(res.positions, res.obstacle_centers, res.obstacle_radii, sc.vehicle.radius)
    if braking:
        assert clearance.min() >= 0.0
        assert res.positions[-1, 0, 0] > 12.0  # got past
        vel = np.diff(res.positions[:, 0, :2], axis=0) / sc.dt
        assert np.hypot(vel[:, 0], vel[:, 1]).max() <= 1.05 * sc.planar_mpc.max_speed
    else:
        assert clearance.min() < -0.1
