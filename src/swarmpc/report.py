"""The text report printed after a run: Table V beside the paper's, safety and solver figures.

Agents are numbered from 0 here as everywhere in swarmpc (the order of [[agents]], the CSV's
``agent`` column, the figures, the viewer); the paper's agents 1, 2, 3 are agents 0, 1, 2.
"""

from __future__ import annotations

from .metrics import PAPER_TABLE_V
from .result import SimulationResult
from .scenario import Scenario

#: What makes a scenario one of the paper's cases: what is flown (not how it is controlled).
_MISSION_KEYS = ("duration", "dt", "vehicle", "reference", "agents", "obstacles", "wind", "communication",
                 "failures")


def paper_case(scenario: Scenario) -> str | None:
    """"case1" or "case2" when ``scenario`` flies that case of the paper (same duration, step,
    vehicle, reference, agents, obstacles, still air, ideal links, no failures), whatever its
    name and its controller settings (preset, formulation, solver, plant); otherwise None."""
    from .scenario import load_scenario

    mine = scenario.model_dump(mode="json", include=set(_MISSION_KEYS))
    for case in PAPER_TABLE_V:
        if mine == load_scenario(case).model_dump(mode="json", include=set(_MISSION_KEYS)):
            return case
    return None


def _fmt(value) -> str:
    if value is None:
        return "-"
    return f"{value:.3f}"


def format_report(result: SimulationResult) -> str:
    m = result.metrics
    sc = result.scenario
    case = paper_case(sc)
    paper = PAPER_TABLE_V.get(case) if case else None
    n = result.n_agents
    head = ["", "MSE x", "MSE y", "MSE z"] + [f"dist a{i}" for i in range(min(n, 6))]
    rows = [["swarmpc", _fmt(m["mse"]["x"]), _fmt(m["mse"]["y"]), _fmt(m["mse"]["z"])]
            + [_fmt(d) for d in m["mean_distance"][:6]]]
    if paper:
        rows.append([f"paper (Table V, {case})"] + [_fmt(paper["mse"][a]) for a in "xyz"]
                    + [_fmt(d) for d in paper["mean_distance"][:6]])
    widths = [max(len(r[i]) for r in [head] + rows) for i in range(len(head))]
    lines = [f"{sc.name}: {n} agents, {m['steps']} steps of {sc.dt} s, formulation "
             f"{sc.avoidance.formulation.value}, solver {sc.simulation.solver.value}, "
             f"plant {sc.simulation.integrator.value}"]
    for r in [head] + rows:
        lines.append("  ".join(c.rjust(w) for c, w in zip(r, widths)))
    diameter = 2 * sc.vehicle.radius
    lines.append(
        f"safety: min separation {_fmt(m['min_separation'])} m (need {diameter:.3f}), "
        f"collision steps {m['collisions']}, min obstacle clearance {_fmt(m['min_obstacle_clearance'])} m"
    )
    ch = m["chatter_deg_per_step"]
    lines.append(f"inputs: chatter {ch['mean']:.3f} deg/step mean, {ch['p99']:.3f} p99; "
                 f"max tilt {m['max_tilt_deg']:.1f} deg")
    s = m["solver"]
    lines.append(
        f"solver: altitude {s['altitude']['solves']} solves, {s['altitude']['terminal_soft_fallbacks']} terminal "
        f"soft fallbacks, median {s['altitude']['median_ms']:.3f} ms; planar median {s['planar']['median_ms']:.3f} ms, "
        f"p99 {s['planar']['p99_ms']:.3f} ms, {s['planar']['failures']} failures, {s['planar']['holds']} holds, "
        f"slack used in {s['planar']['slack_used_steps']} solves (max {s['planar']['max_slack_m']:.3f} m)"
    )
    lines.append(f"wall time {m['wall_time_s']:.2f} s")
    for warning in m.get("warnings", []):
        lines.append(f"warning: {warning}")
    return "\n".join(lines)
