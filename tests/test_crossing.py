"""Crossing traffic: agents that swap places through one point (docs/safety.md, "Crossing traffic").

N agents on a circle each fly to the antipodal point (a hover reference at the centre, each
agent's offset its goal), so every straight path passes through the centre at once. Distances are
recomputed here with NumPy from the recorded positions.
"""

from __future__ import annotations

import numpy as np
import pytest

import swarmpc
from swarmpc.scenario import parse_scenario

from independent import closest_pair_per_step

ARRIVED = 0.3  # m: every agent this close to its goal


def swap(n: int, radius: float, duration: float, jitter: float):
    """The swap scenario: N agents at angles 2 pi k / N + jitter on a circle of ``radius`` (m)."""
    angles = 2.0 * np.pi * np.arange(n) / n + jitter
    starts = [[radius * np.cos(a), radius * np.sin(a), -2.0] for a in angles]
    data = {"name": f"swap{n}", "duration": duration,
            "reference": {"type": "hover", "position": [0.0, 0.0, -2.0]},
            "agents": [{"start": s, "offset": [-s[0], -s[1], 0.0]} for s in starts],
            "simulation": {"integrator": "rk4"}, "avoidance": {"crossing_rule": True}}
    sc = parse_scenario(data, "swap")
    return sc, swarmpc.Simulation(sc).run()


def arrival_time(sc, res) -> float | None:
    """s: the first time every agent is within ARRIVED of its goal (None: never)."""
    arrived = np.all(np.linalg.norm(res.positions - res.reference, axis=-1) < ARRIVED, axis=1)
    return float(np.argmax(arrived) * sc.dt) if arrived.any() else None


@pytest.mark.parametrize("jitter", [0.01, 0.0])
def test_ten_agent_swap_keeps_separation_and_arrives(jitter):
    sc, res = swap(10, 4.0, 12.0, jitter)
    sep = closest_pair_per_step(res.positions)
    assert sep.min() >= 2.0 * sc.vehicle.radius, (sep.min(), int(np.argmin(sep)))
    g = res.metrics["guarantee"]
    assert g["near_infeasible_steps"] == 0  # condition (B) at every step
    # the audit rebuilds the turned planes of the closing pairs and finds every row met (with the
    # plain planes it would count rows the agents never had as unmet)
    assert g["planes_checked"] > 100 and g["unmet_plane_rows"] == 0, g
    when = arrival_time(sc, res)
    assert when is not None and when < 11.0, when


def test_sixteen_agent_campaign_swap_keeps_separation_and_arrives():
    """Trial 0 of the 16-agent swap campaign (6 m circle, jittered starts): without the far gap the
    pairs that fly at each other cannot brake within the horizon and two come within 0.08 m."""
    from swarmpc.campaign import TrialSpec, make_scenario

    sc = make_scenario(TrialSpec("safe", 16, 0, 0, 14.0, kind="swap"))
    res = swarmpc.Simulation(sc).run()
    assert closest_pair_per_step(res.positions).min() >= 2.0 * sc.vehicle.radius
    assert np.linalg.norm(res.positions[-1] - res.reference[-1], axis=-1).max() < ARRIVED
    assert res.metrics["guarantee"]["unmet_plane_rows"] == 0


def test_symmetric_six_agent_swap_arrives():
    """Exactly symmetric starts: without the right-hand turn of the planes the six agents meet at the
    centre, press on their planes from all sides and stand there (30 s without arriving)."""
    sc, res = swap(6, 3.0, 16.0, 0.0)
    assert closest_pair_per_step(res.positions).min() >= 2.0 * sc.vehicle.radius
    when = arrival_time(sc, res)
    assert when is not None and when < 15.0, when


def test_the_audit_rebuilds_the_far_gap_the_kernel_adds():
    """guarantee.far_gaps (NumPy, from the recorded plans) and the kernel's _far_gap (from the
    messages' packed plans) agree on every close pair-step of a swap; pairs closing in get a gap."""
    from swarmpc.coordination.messages import PlanMessage
    from swarmpc.coordination.braking import Braking
    from swarmpc.guarantee import far_gaps
    from swarmpc.kernels.planes import _far_gap
    from swarmpc.metrics import pair_distances

    sc, res = swap(4, 2.5, 3.0, 0.01)
    hp = sc.planar_mpc.prediction_horizon
    braking = Braking.of(sc.planar_mpc, sc.vehicle.gravity, sc.dt)
    d = pair_distances(res.positions)
    k, i, j = np.nonzero(d[: res.plans.shape[0] - 1] < 3.0)
    keep = (i < j) & (k > 0)
    k, i, j = k[keep], i[keep], j[keep]
    s = k - 1  # ideal links: the plan pair of the previous step
    audit = far_gaps(res, k, s, i, j)
    kernel = []
    for kk, ii, jj, ss in zip(k, i, j, s):
        own, other = (PlanMessage(a, int(ss), 0.0, res.plans[ss, a].astype(float), np.zeros(3), 0.3).packed
                      for a in (ii, jj))
        kernel.append(_far_gap(own, 2, hp + 1, other, 2, hp + 1, int(kk - ss) + hp, sc.dt, braking.decel,
                               braking.jerk, braking.lag))
    assert np.allclose(audit, kernel, rtol=1e-9, atol=1e-12)
    assert (audit > 0.05).any() and (audit == 0.0).any()  # closing pairs get a gap, the others none

