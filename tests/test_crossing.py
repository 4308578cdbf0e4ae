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


def test_symmetric_six_agent_swap_arrives():
    """Exactly symmetric starts: without the right-hand turn of the planes the six agents meet at the
    centre, press on their planes from all sides and stand there (30 s without arriving)."""
    sc, res = swap(6, 3.0, 16.0, 0.0)
    assert closest_pair_per_step(res.positions).min() >= 2.0 * sc.vehicle.radius
    when = arrival_time(sc, res)
    assert when is not None and when < 15.0, when
