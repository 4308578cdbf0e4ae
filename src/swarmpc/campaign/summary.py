"""Campaign outputs: trials.csv (one row per trial), summary.csv and its printed table (summary.png:
:func:`swarmpc.viz.campaign.plot_summary`).

Summary per formulation and N (over that group's trials): success rate; trials with a separation
or obstacle violation; the worst (smallest) min separation and min obstacle clearance (clearance
over trials with obstacles); the worst (largest) per-trial chatter p99 and the mean chatter; the
mean over trials of the mean and last-third distances to the reference; the median over trials of
the per-trial planar solve median and p99 (ms); mean wall time per trial; trials with a violation
by its cause (``guarantee.py``: (A) plans, (D) unsensed obstacle, (B) infeasible near rows,
(C) tracking beyond the tightening, the first two steps, and unexplained). For the goal kinds
(swap, transitions) also: trials in which every agent arrived, the median and the largest
arrival time over those trials, and the largest final distance of an agent to its goal.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

SUMMARY_COLUMNS: tuple[str, ...] = (
    "kind", "formulation", "agents", "trials", "successes", "success_rate", "separation_violation_trials",
    "obstacle_violation_trials", "trials_with_obstacles", "errors", "min_separation", "min_obstacle_clearance",
    "chatter_p99_deg_max", "chatter_mean_deg", "mean_distance", "tail_distance", "tail_bound",
    "planar_median_ms", "planar_p99_ms", "wall_time_s_mean",
    # trials with a violation, by the first condition of guarantee.py that failed before it
    "cause_plans_trials", "cause_unsensed_trials", "cause_infeasible_trials", "cause_tracking_trials",
    "cause_start_trials", "unexplained_trials",
    # goal kinds (blank for follow): over the trials where every agent arrived
    "arrived_trials", "arrival_time_median_s", "arrival_time_max_s", "final_goal_error_max",
)
CAUSES = ("plans", "unsensed", "infeasible", "tracking", "start")


def format_cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.10g}"
    return str(value)


def write_csv(path: Path, columns: tuple[str, ...], rows: list[dict]) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([format_cell(row.get(c)) for c in columns])


def read_csv(path: Path) -> list[dict]:
    """Rows as dicts of strings (as written)."""
    with path.open(newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


_INT_COLUMNS = ("agents", "trial", "seed", "n_obstacles", "separation_violation_steps", "obstacle_violation_steps",
                "slack_used_solves", "planar_holds", "near_slack_solves", "tracking_excess_steps",
                "plan_mismatch_steps", "agents_arrived", "violations_plans", "violations_unsensed",
                "violations_infeasible", "violations_tracking", "violations_start", "violations_unexplained")
_TEXT_COLUMNS = ("kind", "formulation", "reference", "error")


def read_trials(path: Path) -> list[dict]:
    """trials.csv back as typed rows (what :func:`summarize` takes): ints, floats, bools, None for blanks."""
    rows = []
    for raw in read_csv(path):
        row: dict = {}
        for key, text in raw.items():
            if key in _TEXT_COLUMNS:
                row[key] = text
            elif key == "success":
                row[key] = text == "true"
            elif text == "":
                row[key] = None
            else:
                row[key] = int(text) if key in _INT_COLUMNS else float(text)
        rows.append(row)
    return rows


def _values(rows: list[dict], key: str) -> np.ndarray:
    vals = [float(r[key]) for r in rows if r.get(key) not in (None, "")]
    return np.array(vals, dtype=float)


def _agg(vals: np.ndarray, how) -> float | None:
    return float(how(vals)) if vals.size else None


def summarize(rows: list[dict]) -> list[dict]:
    """One summary row per (formulation, N), in first-seen order of formulations and ascending N."""
    groups: dict[tuple[str, int], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["formulation"], int(r["agents"])), []).append(r)
    forms = list(dict.fromkeys(r["formulation"] for r in rows))
    out = []
    for key in sorted(groups, key=lambda k: (forms.index(k[0]), k[1])):
        g = groups[key]
        ok = [r for r in g if not r["error"]]
        successes = sum(1 for r in g if r["success"] is True)
        kind = g[0].get("kind") or "follow"
        out.append({
            "kind": kind, "formulation": key[0], "agents": key[1], "trials": len(g), "successes": successes,
            "success_rate": successes / len(g),
            "separation_violation_trials": sum(1 for r in ok if r["separation_violation_steps"] > 0),
            "obstacle_violation_trials": sum(1 for r in ok if r["obstacle_violation_steps"] > 0),
            "trials_with_obstacles": sum(1 for r in g if r["n_obstacles"] > 0),
            "errors": len(g) - len(ok),
            "min_separation": _agg(_values(ok, "min_separation"), np.min),
            "min_obstacle_clearance": _agg(_values(ok, "min_obstacle_clearance"), np.min),
            "chatter_p99_deg_max": _agg(_values(ok, "chatter_p99_deg"), np.max),
            "chatter_mean_deg": _agg(_values(ok, "chatter_mean_deg"), np.mean),
            "mean_distance": _agg(_values(ok, "mean_distance"), np.mean),
            "tail_distance": _agg(_values(ok, "tail_distance"), np.mean),
            "tail_bound": ok[0]["tail_bound"] if ok else None,
            "planar_median_ms": _agg(_values(ok, "planar_median_ms"), np.median),
            "planar_p99_ms": _agg(_values(ok, "planar_p99_ms"), np.median),
            "wall_time_s_mean": _agg(_values(g, "wall_time_s"), np.mean),
            **{f"cause_{c}_trials": sum(1 for r in ok if (r.get(f"violations_{c}") or 0) > 0) for c in CAUSES},
            "unexplained_trials": sum(1 for r in ok if (r.get("violations_unexplained") or 0) > 0),
            **(_goal_summary(ok) if kind != "follow" else {}),
        })
    return out


def _goal_summary(ok: list[dict]) -> dict:
    """The goal kinds' summary figures of a group's trials that ran."""
    arrivals = _values(ok, "arrival_time_s")
    return {"arrived_trials": int(arrivals.size), "arrival_time_median_s": _agg(arrivals, np.median),
            "arrival_time_max_s": _agg(arrivals, np.max),
            "final_goal_error_max": _agg(_values(ok, "final_goal_error_max"), np.max)}


def _f(value, digits=3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


TABLE_HEAD = ("formulation", "N", "trials", "success", "sep. viol.", "obst. viol.", "min sep. m",
              "min clear. m", "chatter p99 max", "mean dist. m", "last-third dist. m (bound)",
              "planar solve ms med/p99", "wall s/trial", "causes (A/D/B/C/start/unexpl.)")


GOAL_TABLE_HEAD = ("kind", "formulation", "N", "trials", "success", "sep. viol.", "min sep. m", "arrived",
                   "arrival s med/max", "final goal err. max m", "chatter p99 max", "planar solve ms med/p99",
                   "wall s/trial", "causes (A/D/B/C/start/unexpl.)")


def _causes(s: dict) -> str:
    return "/".join(str(s.get(f"cause_{c}_trials", 0)) for c in CAUSES) + f"/{s.get('unexplained_trials', 0)}"


def _goal_row(s: dict) -> tuple[str, ...]:
    return (s["kind"], s["formulation"], str(s["agents"]), str(s["trials"]), f"{100 * s['success_rate']:.0f} %",
            str(s["separation_violation_trials"]), _f(s["min_separation"]), f"{s['arrived_trials']}/{s['trials']}",
            f"{_f(s['arrival_time_median_s'], 1)}/{_f(s['arrival_time_max_s'], 1)}", _f(s["final_goal_error_max"], 2),
            _f(s["chatter_p99_deg_max"], 2), f"{_f(s['planar_median_ms'], 2)}/{_f(s['planar_p99_ms'], 2)}",
            _f(s["wall_time_s_mean"], 1), _causes(s))


def _head(summary: list[dict]) -> tuple[str, ...]:
    return GOAL_TABLE_HEAD if any(s.get("kind", "follow") != "follow" for s in summary) else TABLE_HEAD


def table_rows(summary: list[dict]) -> list[tuple[str, ...]]:
    """The table's rows: the follow columns, or for a goal kind's summary the goal columns."""
    if _head(summary) is GOAL_TABLE_HEAD:
        return [_goal_row(s) for s in summary]
    rows = []
    for s in summary:
        bound = "" if s["tail_bound"] is None else f" (< {s['tail_bound']:.2f})"
        rows.append((
            s["formulation"], str(s["agents"]), str(s["trials"]), f"{100 * s['success_rate']:.0f} %",
            str(s["separation_violation_trials"]), f"{s['obstacle_violation_trials']}/{s['trials_with_obstacles']}",
            _f(s["min_separation"]), _f(s["min_obstacle_clearance"]), _f(s["chatter_p99_deg_max"], 2),
            _f(s["mean_distance"], 2), _f(s["tail_distance"], 2) + bound,
            f"{_f(s['planar_median_ms'], 2)}/{_f(s['planar_p99_ms'], 2)}", _f(s["wall_time_s_mean"], 1),
            _causes(s),
        ))
    return rows


def format_table(summary: list[dict]) -> str:
    """The summary as aligned text (what the CLI prints)."""
    head = _head(summary)
    rows = [head] + table_rows(summary)
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in rows)


def format_markdown(summary: list[dict]) -> str:
    """The summary as a Markdown table (for the README)."""
    head = _head(summary)
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in table_rows(summary)]
    return "\n".join(lines)
