"""guarantee.py: the conditions (A)-(D) of the safe formulation's argument, evaluated on real runs,
and the filing of every violation under the condition that failed (none may be unexplained)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarmpc import Simulation
from swarmpc.guarantee import LOOKAHEAD, audit, tracking_errors
from swarmpc.result import PlanPairs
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
    # most messages lost: at some steps every exchange of the pair in the plan window was lost
    # at least one way, so the two agents hold no plan pair in common
    lossy = HEAD_ON + "[communication]\nloss = 0.8\nseed = 3\n"
    res = Simulation(loads_scenario(lossy)).run()
    g = res.metrics["guarantee"]
    assert g["plan_mismatch_steps"] > 0
    assert g["separation_violations"]["unexplained"] == 0
    # the planes of the common (or, without one, the newest) plan pairs rebuilt: every agent met its own
    assert g["unmet_plane_rows"] == 0 and g["planes_checked"] > g["plan_mismatch_steps"]


# -- the planes, rebuilt from the recorded plans -------------------------------------------------
def _rows(result, k, i, j, h):
    """Agent i's row with j at prediction step h, rebuilt here from the plans (NumPy, no audit code):
    the plan pair of step k-1 (ideal links), the normal from j's plan point to i's, the midpoint
    (equal radii), and the offset r_ag + eps(h); returns n^T P_i^k(h) - offset."""
    av = result.scenario.avoidance
    own, other = result.plans[k - 1, i, h + 1], result.plans[k - 1, j, h + 1]  # t_{k+h}: row h+1 of k-1
    n = (own - other) / np.linalg.norm(own - other)
    eps = av.margin + av.margin_growth * min(h, av.margin_growth_steps)
    return n @ result.plans[k, i, h] - (n @ (0.5 * (own + other)) + result.scenario.vehicle.radius + eps)


def test_the_audit_rebuilds_planes_the_plans_meet(safe_run):
    g = audit(safe_run)
    assert g["planes_checked"] > 50 and g["unmet_plane_rows"] == 0 and g["plan_mismatch_steps"] == 0
    # the far rows press: the plans sit on some of their planes (so a wrong plane would show)
    hp = safe_run.plans.shape[2] - 1
    close = np.flatnonzero(np.linalg.norm(safe_run.positions[:, 0] - safe_run.positions[:, 1], axis=1) < 1.0)
    margins = np.array([[_rows(safe_run, k, a, 1 - a, h) for h in range(2, hp)] for k in close[close > 0]
                        for a in (0, 1)])
    assert margins.min() > -1e-6 and (np.abs(margins) < 1e-6).any()


def test_a_plan_that_crosses_its_plane_is_caught(safe_run):
    """Agent 1's plan moved 1 cm towards agent 0 at one step where its rows press: the bookkeeping
    (plan steps, slack) says all is well, the rebuilt plane does not."""
    close = np.flatnonzero(np.linalg.norm(safe_run.positions[:, 0] - safe_run.positions[:, 1], axis=1) < 1.0)
    k = int(close[close > 0][0]) + 5
    plans = safe_run.plans.copy()
    toward = safe_run.positions[k, 0] - safe_run.positions[k, 1]
    plans[k, 1, 2:] += 0.01 * toward / np.linalg.norm(toward)
    g = audit(dataclasses.replace(safe_run, plans=plans))
    assert g["unmet_plane_rows"] > 0  # the rows that had less than 1 cm of room
    assert g["plan_mismatch_steps"] == 0 and audit(safe_run)["unmet_plane_rows"] == 0
    g = audit(_squeeze(dataclasses.replace(safe_run, plans=plans), k + LOOKAHEAD, 1))
    assert g["separation_violations"]["total"] == 1 and g["violations_after_unmet_planes"] == 1


@pytest.fixture(scope="module")
def oblique_run():
    """A pair meeting off-axis and at different heights (no symmetry makes planes coincide)."""
    text = HEAD_ON.replace("start = [2.0, 0.0, -1.0]", "start = [1.6, 1.2, -1.3]")
    return Simulation(loads_scenario(text)).run()


def test_planes_from_different_plan_pairs_are_a_mismatch(oblique_run):
    """Agent 1 said to have used the plans of k-3 for 20 steps while both were moving (a loss one
    way): the two agents' planes differ, and a contact two steps later is filed under plans."""
    g = audit(oblique_run)
    assert g["plan_mismatch_steps"] == 0 and g["unmet_plane_rows"] == 0 and g["planes_checked"] > 20
    d = np.linalg.norm(oblique_run.positions[:, 0] - oblique_run.positions[:, 1], axis=1)
    ks = np.flatnonzero(d < 1.0)[:20]
    assert ks.min() > 3
    ps = oblique_run.plan_steps.copy()
    ps[ks, 1, 0] = ks - 3
    lossy = dataclasses.replace(oblique_run, plan_pairs=PlanPairs.from_dense(ps))
    assert audit(lossy)["plan_mismatch_steps"] == 20
    g = audit(_squeeze(lossy, int(ks[5]) + LOOKAHEAD, 1))
    assert g["separation_violations"]["total"] == 1 and g["separation_violations"]["plans"] == 1
    assert audit(_squeeze(oblique_run, int(ks[5]) + LOOKAHEAD, 1))["separation_violations"]["plans"] == 0


def test_planes_held_still_are_one_plane_whatever_the_step_numbers(oblique_run):
    """Plans that did not change from k-2 to k-1 give one plane from either step (the audit
    compares planes, not step numbers); once they change, the same step numbers do not."""
    ps = oblique_run.plan_steps.copy()
    plans = oblique_run.plans.copy()
    plans[-30:] = oblique_run.positions[-1][None, :, None]  # the last 30 steps: plans that hold still
    ps[-20:, 1, 0] -= 1
    pairs = PlanPairs.from_dense(ps)
    assert audit(dataclasses.replace(oblique_run, plans=plans, plan_pairs=pairs))["plan_mismatch_steps"] == 0
    assert audit(dataclasses.replace(oblique_run, plan_pairs=pairs))["plan_mismatch_steps"] > 0


def test_a_loaded_run_folder_audits_the_same(safe_run, tmp_path):
    """Plans are stored as float32: the rebuilt planes still agree with the controllers' rows."""
    from swarmpc import SimulationResult

    g = audit(SimulationResult.load(safe_run.save(tmp_path)))
    assert g["unmet_plane_rows"] == 0 and g["plan_mismatch_steps"] == 0 and g["planes_checked"] > 50
