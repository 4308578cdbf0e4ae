"""Run campaign trials, serially, in worker processes or on a cluster, and turn each result into one CSV row.

A trial's figures depend only on its :class:`~swarmpc.campaign.generator.TrialSpec`, so a parallel
run gives the same rows as a serial one (timing columns excepted) and :func:`run_trial` re-runs any
single trial alone. Local workers are forked from the parent after the simulator is imported, so
every trial of a campaign runs the same code (:mod:`.backends` checks a cluster's workers).

Success of a ``follow`` trial: no step with two centres closer than 2 r_ag, no step with an agent
closer than r_ag + r_obs to an obstacle centre, and the mean distance to the reference over the
last third of the run (averaged over agents) below ``tail_bound(N) = 1 m + 1.4 r_ag sqrt(N)``. The second term is
twice the mean distance of the tightest possible cluster, N discs of radius r_ag packed hexagonally
around the reference point ((2/3) r_ag sqrt(N / 0.9069) ~ 0.70 r_ag sqrt(N)): all agents track one
reference, so they cannot all sit on it; the 1 m allows for lag behind a moving reference. With
r_ag = 0.3 m it is 1.73, 1.94, 2.33 and 2.88 m for N = 3, 5, 10 and 20 (a swarm that lost the
reference, e.g. stuck behind an obstacle, is several metres off within seconds). Success of a
``swap`` or ``transitions`` trial, and its arrival time: :mod:`.kinds` (``tail_bound`` blank,
``tail_distance`` the mean distance to the goals over the last third).
"""

from __future__ import annotations

import math
import os
import re
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, BrokenExecutor, Executor, wait

import numpy as np

from .generator import Conditions, TrialSpec, make_scenario

#: trials.csv columns, in order.
TRIAL_COLUMNS: tuple[str, ...] = (
    "kind", "formulation", "agents", "trial", "seed", "reference", "n_obstacles", "duration_s", "success",
    "min_separation", "min_obstacle_clearance", "separation_violation_steps", "obstacle_violation_steps",
    "chatter_mean_deg", "chatter_p99_deg", "mean_distance", "tail_distance", "tail_bound", "final_distance",
    # goal kinds (swap, transitions; blank for follow): kinds.goal_columns
    "arrival_time_s", "final_goal_error_max", "agents_arrived",
    "planar_median_ms", "planar_p99_ms", "slack_used_solves", "planar_holds",
    # guarantee.audit: conditions (A)-(D) and the cause of each violation (pair- or agent-steps)
    "near_slack_solves", "max_tracking_error", "tracking_excess_steps", "plan_mismatch_steps",
    "violations_plans", "violations_unsensed", "violations_infeasible", "violations_tracking",
    "violations_start", "violations_unexplained",
    "error", "wall_time_s",
)
#: columns that measure time on the machine, so differ between otherwise identical runs.
TIMING_COLUMNS: tuple[str, ...] = ("planar_median_ms", "planar_p99_ms", "wall_time_s")
TAIL_FRACTION = 1.0 / 3.0


def tail_bound(agents: int, radius: float) -> float:
    """Success bound on the mean distance to the reference over the last third, m (module docstring)."""
    return 1.0 + 1.4 * radius * math.sqrt(agents)


def trial_row(spec: TrialSpec, result) -> dict:
    """The trials.csv row of a finished simulation."""
    m = result.metrics
    sc = result.scenario
    dist = np.linalg.norm(result.positions - result.reference, axis=2)  # (K+1, N)
    tail = dist[dist.shape[0] - max(1, int(dist.shape[0] * TAIL_FRACTION)):]
    bound = tail_bound(spec.agents, sc.vehicle.radius)
    tail_distance = float(tail.mean())
    planar = m["solver"]["planar"]
    sep_steps, obs_steps = int(m["collisions"]), int(m["obstacle_violations"])
    success = sep_steps == 0 and obs_steps == 0 and tail_distance < bound
    goal: dict = {"arrival_time_s": None, "final_goal_error_max": None, "agents_arrived": None}
    if spec.kind != "follow":
        from .kinds import goal_columns

        goal = goal_columns(result, obs_steps)
        success, bound = goal.pop("success"), None
    return {
        "kind": spec.kind, "formulation": spec.formulation, "agents": spec.agents, "trial": spec.trial,
        "seed": spec.seed,
        "reference": sc.reference.type, "n_obstacles": len(sc.obstacles), "duration_s": sc.duration,
        "success": bool(success),
        "min_separation": m["min_separation"], "min_obstacle_clearance": m["min_obstacle_clearance"],
        "separation_violation_steps": sep_steps, "obstacle_violation_steps": obs_steps,
        "chatter_mean_deg": m["chatter_deg_per_step"]["mean"], "chatter_p99_deg": m["chatter_deg_per_step"]["p99"],
        "mean_distance": float(dist.mean()), "tail_distance": tail_distance, "tail_bound": bound,
        "final_distance": float(dist[-1].mean()), **goal,
        "planar_median_ms": planar["median_ms"], "planar_p99_ms": planar["p99_ms"],
        "slack_used_solves": int(planar["slack_used_steps"]), "planar_holds": int(planar["holds"]),
        **audit_columns(m["guarantee"]),
        "error": "", "wall_time_s": float(result.wall_time_s),
    }


def audit_columns(g: dict) -> dict:
    """trials.csv columns of metrics.json "guarantee" (causes summed over pairs and obstacles)."""
    sep, obs = g["separation_violations"], g["obstacle_violations"]
    return {
        "near_slack_solves": g["near_infeasible_steps"], "max_tracking_error": g["max_tracking_error_m"],
        "tracking_excess_steps": g["tracking_excess_steps"], "plan_mismatch_steps": g["plan_mismatch_steps"],
        "violations_plans": sep["plans"], "violations_unsensed": obs["unsensed"],
        **{f"violations_{c}": sep[c] + obs[c] for c in ("infeasible", "tracking", "start", "unexplained")},
    }


def error_row(spec: TrialSpec, exc: BaseException, wall_time_s: float | None = None) -> dict:
    """The trials.csv row of a trial that raised: failed, its figures blank, ``error`` naming the exception."""
    row = {col: None for col in TRIAL_COLUMNS}
    where = ""
    remote = getattr(exc.__cause__, "tb", None)  # raised in a local pool's worker: its traceback as text
    frames = re.findall(r'File "([^"]+)", line (\d+)', remote) if isinstance(remote, str) else []
    if frames:
        where = f" ({os.path.basename(frames[-1][0])}:{frames[-1][1]})"
    elif exc.__traceback__ is not None:
        last = traceback.extract_tb(exc.__traceback__)[-1]
        where = f" ({os.path.basename(last.filename)}:{last.lineno})"
    message = " ".join(f"{type(exc).__name__}: {exc}".split())[:500]  # one line, whatever the message
    row.update(kind=spec.kind, formulation=spec.formulation, agents=spec.agents, trial=spec.trial,
               seed=spec.seed, duration_s=spec.duration, success=False, error=message + where, wall_time_s=wall_time_s)
    try:
        scenario = make_scenario(spec)
        row.update(reference=scenario.reference.type, n_obstacles=len(scenario.obstacles), duration_s=scenario.duration)
    except Exception:  # noqa: BLE001  (the scenario itself may be what raised)
        pass
    return row


def run_trial(spec: TrialSpec) -> dict:
    """Generate, fly and score one trial; a crash becomes a failed row naming the exception."""
    from ..simulation import Simulation

    t0 = time.perf_counter()
    try:
        return trial_row(spec, Simulation(make_scenario(spec)).run())
    except Exception as exc:  # a trial that crashes is a failure to report, not a reason to stop
        return error_row(spec, exc, time.perf_counter() - t0)


def _cost(spec: TrialSpec) -> float:
    """Rough relative run time, to start the longest trials first."""
    return spec.agents ** 1.3 * spec.duration


def run_trials(specs: Sequence[TrialSpec], workers: int = 1,
               on_row: Callable[[TrialSpec, dict], None] | None = None,
               executor: Executor | None = None, trial: Callable[[TrialSpec], dict] = run_trial) -> list[dict]:
    """Rows for ``specs``, in the order of ``specs``; ``on_row`` is called in this process as each
    trial finishes. Runs ``trial(spec)`` on ``executor`` (any :class:`concurrent.futures.Executor`:
    :mod:`.backends`), longest trials first; without one, on a local pool of ``workers`` forked
    processes, or here one after the other for one worker. A trial whose call raises (on an
    executor it may have killed its worker) becomes an error row; a pool that breaks stops the run."""
    if executor is None:
        from .backends import open_local

        with open_local(min(workers, len(specs)) if len(specs) > 1 else 1) as pool:
            if pool.executor is not None:
                return run_trials(specs, on_row=on_row, executor=pool.executor, trial=trial)
        rows = []
        for spec in specs:
            t0 = time.perf_counter()
            try:
                rows.append(trial(spec))
            except Exception as exc:  # noqa: BLE001  (as on an executor: the row says what happened)
                rows.append(error_row(spec, exc, time.perf_counter() - t0))
            if on_row:
                on_row(spec, rows[-1])
        return rows
    rows: list[dict | None] = [None] * len(specs)
    order = sorted(range(len(specs)), key=lambda i: -_cost(specs[i]))
    pending = {executor.submit(trial, specs[i]): i for i in order}
    try:
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                i = pending.pop(fut)
                try:
                    rows[i] = fut.result()
                except BrokenExecutor:
                    raise
                except Exception as exc:  # noqa: BLE001  (the worker died, or the trial could not be sent)
                    rows[i] = error_row(specs[i], exc)
                if on_row:
                    on_row(specs[i], rows[i])
    finally:
        for fut in pending:  # stopped early: what has not started does not start
            fut.cancel()
    return rows  # type: ignore[return-value]


def campaign_specs(agents: Iterable[int], trials: int, seed: int, formulations: Iterable[str],
                   duration: float, conditions: Conditions = Conditions(),
                   overrides: tuple = (), kind: str = "follow", crossing_rule: bool = True) -> list[TrialSpec]:
    """Every (formulation, N, trial) of a campaign, formulation-major."""
    return [TrialSpec(f, n, t, seed, duration, conditions, tuple(overrides), kind, crossing_rule)
            for f in formulations for n in agents for t in range(trials)]
