"""The text report printed after a run: Table V beside the paper's, safety and solver figures."""

from __future__ import annotations

from .metrics import PAPER_TABLE_V
from .result import SimulationResult


def _fmt(value) -> str:
    if value is None:
        return "-"
    return f"{value:.3f}"


def format_report(result: SimulationResult) -> str:
    m = result.metrics
    sc = result.scenario
    paper = PAPER_TABLE_V.get(sc.name)
    n = result.n_agents
    head = ["", "MSE x", "MSE y", "MSE z"] + [f"dist a{i + 1}" for i in range(min(n, 6))]
    rows = [["swarmpc", _fmt(m["mse"]["x"]), _fmt(m["mse"]["y"]), _fmt(m["mse"]["z"])]
            + [_fmt(d) for d in m["mean_distance"][:6]]]
    if paper:
        rows.append(["paper (Table V)"] + [_fmt(paper["mse"][a]) for a in "xyz"]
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
    return "\n".join(lines)
