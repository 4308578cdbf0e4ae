"""guarantee.py: the conditions (A)-(D) of the safe formulation's argument, evaluated on real runs,
and the filing of every violation under the condition that failed (none may be unexplained)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarmpc import Simulation
from swarmpc.guarantee import LOOKAHEAD, audit, tracking_errors
from swarmpc.scenario import loads_scenario

HEAD_ON = """name = "pair"
duration = 4.0
[reference]
type = "line"
start = [0.0, 0.0, -1.0]
velocity = [0.0, 0.0, 0.0]
[[agents]]
start = [-2.0, 0.0, -1.0]
[[agents]]
start = [2.0, 0.0, -1.0]
"""


@pytest.fixture(scope="module")
def safe_run():
    return Simulation(loads_scenario(HEAD_ON)).run()


def test_tracking_errors_are_plan_versus_plant(safe_run):
    err = tracking_errors(safe_run)
    k, i = 30, 1
    expected = np.linalg.norm(safe_run.positions[k + LOOKAHEAD, i] - safe_run.plans[k, i, LOOKAHEAD])
    assert err[k, i] == pytest.approx(expected)
    assert np.isnan(err[-LOOKAHEAD:]).all()


def test_ideal_links_meet_every_condition(safe_run):
    g = safe_run.metrics["guarantee"]
    assert g["separation_violations"]["total"] == 0
    assert g["near_infeasible_steps"] == 0 and g["plan_mismatch_steps"] == 0
    assert g["tracking_excess_steps"] == 0 and 0.0 < g["max_tracking_error_m"] < g["eps2_m"]
    ps = safe_run.plan_steps
    k = np.arange(ps.shape[0])
    # (A) with ideal links both agents pair the plans of step k-1 (the handshake at k = 0)
    assert (ps[:, 0, 1] == k - 1).all() and (ps[:, 1, 0] == k - 1).all()


def _squeeze(result, step, agent):
    """The run with ``agent`` teleported onto agent 0 at ``step`` (a separation violation)."""
    pos = result.states.copy()
    pos[step, agent, :3] = pos[step, 0, :3] + np.array([0.1, 0.0, 0.0])
    return dataclasses.replace(result, states=pos)


def test_a_violation_the_plans_did_not_allow_is_filed_under_tracking(safe_run):
    g = audit(_squeeze(safe_run, 100, 1))
    assert g["separation_violations"]["total"] == 1
    assert g["separation_violations"]["tracking"] == 1  # agent 1 left its plan by > eps(2)
    assert g["separation_violations"]["unexplained"] == 0


def test_near_slack_is_filed_before_tracking(safe_run):
    squeezed = _squeeze(safe_run, 100, 1)
    slack = squeezed.solver.planar_near_slack.copy()
    slack[100 - LOOKAHEAD, 0] = 0.05
    log = dataclasses.replace(squeezed.solver, planar_near_slack=slack)
    g = audit(dataclasses.replace(squeezed, solver=log))
    assert g["separation_violations"]["infeasible"] == 1


def test_paper_rows_violations_are_filed_under_plans():
    res = Simulation(loads_scenario(HEAD_ON + '[avoidance]\nformulation = "paper"\n')).run()
    g = res.metrics["guarantee"]
    assert g["separation_violations"]["total"] > 0
    assert g["separation_violations"]["plans"] == g["separation_violations"]["total"]


def test_one_way_losses_show_up_as_plane_mismatches():
    lossy = HEAD_ON + "[communication]\nloss = 0.5\nseed = 3\n"
    res = Simulation(loads_scenario(lossy)).run()
    g = res.metrics["guarantee"]
    assert g["plan_mismatch_steps"] > 0
    assert g["separation_violations"]["unexplained"] == 0
