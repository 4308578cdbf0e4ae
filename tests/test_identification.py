"""The attitude-lag model of the "safe" preset matches the real inner loop."""

import pytest

from swarmpc import load_scenario
from swarmpc.control.identification import identify_attitude_lag, roll_step_response
from swarmpc.simulation import vehicle_of


def test_preset_lag_matches_the_identified_attitude_loop():
    sc = load_scenario("case1")
    tau = identify_attitude_lag(sc.attitude, vehicle_of(sc), sc.dt)
    assert 0.03 < tau < 0.08  # a 30 rad/s, 0.9-damped loop
    assert sc.planar_mpc.attitude_lag == pytest.approx(tau, rel=0.15)


def test_roll_step_response_settles_near_the_set_point():
    sc = load_scenario("case1")
    resp = roll_step_response(sc.attitude, vehicle_of(sc), sc.dt, steps=100)
    assert resp[0] == 0.0
    assert abs(resp[-1] - 1.0) < 0.1
    assert resp[5] > 0.8  # within 0.1 s
