"""Trials per minute of one campaign on the local process pool and on Dask, in the same run.

    .venv/bin/python benchmarks/campaign_engines.py                  # ~5-8 min on 2 cores
    .venv/bin/python benchmarks/campaign_engines.py --repeats 5 --trials 10 --json runs/engines.json

Each repeat runs the same campaign (default: both formulations, N = 3 and 5, 4 trials each, 12 s
simulated: 16 trials) once per engine, in alternating order, each into a fresh folder, as
``swarmpc campaign`` would: the local pool of ``--workers`` forked processes, and Dask with a
LocalCluster of as many single-threaded workers on 127.0.0.1 (started and stopped inside the run,
so its start-up is counted). Reported per engine: the median over repeats of trials per minute of
the whole call (start-up, trials, summary) and of the trial loop alone, the seconds outside the
loop, and the share of the workers' time in the loop not spent inside a trial (1 - the sum of the
trials' ``wall_time_s`` / (loop time x workers): dispatch, result transfer and the tail where one
worker has nothing left to do); and the ratio dask / local of the medians and the median of the
per-repeat ratios. Then, per engine, the same trials on warm workers (each has flown a short trial
first), through the loop every backend shares: the engine's own cost per trial. The load average at start and end tells
whether other work shared the cores (figures under load are slower, the ratio less so).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

ENGINES = ("local", "dask")


def one_run(engine: str, args, folder: Path) -> dict:
    from swarmpc.campaign import read_csv, run_campaign

    out = folder / engine
    t0 = time.perf_counter()
    run_campaign(out, args.agents, args.trials, args.seed, ("paper", "safe"), duration=args.duration,
                 workers=args.workers, progress=False, backend=engine)
    wall = time.perf_counter() - t0
    meta = json.loads((out / "campaign.json").read_text())
    n = meta["runs"][0]["trials_run"]
    loop = meta["runs"][0]["elapsed_s"]
    in_trials = sum(float(r["wall_time_s"]) for r in read_csv(out / "trials.csv"))
    return {"engine": engine, "trials": n, "wall_s": wall, "loop_s": loop,
            "idle_share": 1.0 - in_trials / (loop * args.workers),
            "outside_loop_s": wall - loop, "trials_per_min": 60.0 * n / wall, "loop_trials_per_min": 60.0 * n / loop}


def warm_loop(engine: str, args) -> dict:
    """The engines' own cost per trial: the same trials on already-warm workers (each has flown one
    trial first: imports and compiled kernels loaded), through the shared submit / wait loop."""
    from swarmpc.campaign.backends import open_backend
    from swarmpc.campaign.generator import TrialSpec
    from swarmpc.campaign.runner import run_trials

    specs = [TrialSpec(f, n, t, args.seed, args.duration) for f in ("paper", "safe") for n in args.agents
             for t in range(args.trials)]
    with open_backend(engine, args.workers) as pool:
        run_trials([TrialSpec("safe", n, 1000 + w, args.seed, 1.0) for w in range(args.workers)
                    for n in args.agents[:1]], executor=pool.executor)  # warm every worker
        t0 = time.perf_counter()
        rows = run_trials(specs, executor=pool.executor)
        loop = time.perf_counter() - t0
    return {"engine": engine, "trials": len(rows), "loop_s": loop, "trials_per_min": 60.0 * len(rows) / loop,
            "median_trial_s": statistics.median(r["wall_time_s"] for r in rows)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--agents", default="3,5")
    p.add_argument("--trials", type=int, default=4)
    p.add_argument("--duration", type=float, default=12.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--json", help="also write the figures as JSON")
    args = p.parse_args()
    args.agents = [int(n) for n in args.agents.split(",")]

    load_start = os.getloadavg()
    runs: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="campaign-engines-") as tmp:
        for rep in range(args.repeats):
            for engine in ENGINES if rep % 2 == 0 else ENGINES[::-1]:
                r = one_run(engine, args, Path(tmp) / f"r{rep}")
                r["repeat"] = rep
                runs.append(r)
                print(f"repeat {rep} {engine:5s}: {r['trials']} trials, {r['wall_s']:6.1f} s, "
                      f"{r['trials_per_min']:6.1f} trials/min ({r['loop_trials_per_min']:6.1f} in the trial loop; "
                      f"{r['outside_loop_s']:4.1f} s start-up and summary; workers idle "
                      f"{100 * r['idle_share']:4.1f} % of the loop)",
                      flush=True)
    warm = []
    for rep in range(args.repeats):
        for engine in ENGINES if rep % 2 == 0 else ENGINES[::-1]:
            w = warm_loop(engine, args)
            w["repeat"] = rep
            warm.append(w)
            print(f"warm workers, repeat {rep} {engine:5s}: {w['trials']} trials, {w['loop_s']:6.1f} s, "
                  f"{w['trials_per_min']:6.1f} trials/min, median trial {w['median_trial_s']:.2f} s", flush=True)
    load_end = os.getloadavg()

    def med(engine: str, key: str) -> float:
        return statistics.median(r[key] for r in runs if r["engine"] == engine)

    paired_loop = [d["loop_trials_per_min"] / loc["loop_trials_per_min"] for loc in runs if loc["engine"] == "local"
                   for d in runs if d["engine"] == "dask" and d["repeat"] == loc["repeat"]]
    paired = [d["trials_per_min"] / loc["trials_per_min"] for loc in runs if loc["engine"] == "local"
              for d in runs if d["engine"] == "dask" and d["repeat"] == loc["repeat"]]
    report = {
        "campaign": {"agents": args.agents, "trials_per_n": args.trials, "formulations": ["paper", "safe"],
                     "duration_s": args.duration, "workers": args.workers, "repeats": args.repeats},
        "machine": {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
                    "python": platform.python_version(), "load_average_start": load_start,
                    "load_average_end": load_end},
        "median_trials_per_min": {e: med(e, "trials_per_min") for e in ENGINES},
        "median_loop_trials_per_min": {e: med(e, "loop_trials_per_min") for e in ENGINES},
        "median_outside_loop_s": {e: med(e, "outside_loop_s") for e in ENGINES},
        "median_idle_share": {e: med(e, "idle_share") for e in ENGINES},
        "dask_over_local": med("dask", "trials_per_min") / med("local", "trials_per_min"),
        "dask_over_local_loop": med("dask", "loop_trials_per_min") / med("local", "loop_trials_per_min"),
        "dask_over_local_paired_median": statistics.median(paired),
        "dask_over_local_loop_paired_median": statistics.median(paired_loop),
        "warm_median_trials_per_min": {e: statistics.median(w["trials_per_min"] for w in warm if w["engine"] == e)
                                       for e in ENGINES},
        "runs": runs, "warm_runs": warm,
    }
    report["warm_dask_over_local"] = (report["warm_median_trials_per_min"]["dask"]
                                      / report["warm_median_trials_per_min"]["local"])
    print(f"\nmachine: {report['machine']['cpus']} cpus, load average {load_start[0]:.2f} at start, "
          f"{load_end[0]:.2f} at end")
    for e in ENGINES:
        print(f"{e:5s}: median {report['median_trials_per_min'][e]:6.1f} trials/min "
              f"({report['median_loop_trials_per_min'][e]:6.1f} in the trial loop), "
              f"{report['median_outside_loop_s'][e]:.1f} s start-up and summary, workers idle "
              f"{100 * report['median_idle_share'][e]:.1f} % of the trial loop")
    print(f"dask / local: {report['dask_over_local']:.3f} (trial loop {report['dask_over_local_loop']:.3f}, "
          f"median of paired repeats {report['dask_over_local_paired_median']:.3f}, "
          f"trial loop {report['dask_over_local_loop_paired_median']:.3f})")
    print(f"warm workers: local {report['warm_median_trials_per_min']['local']:.1f}, dask "
          f"{report['warm_median_trials_per_min']['dask']:.1f} trials/min (median); dask / local "
          f"{report['warm_dask_over_local']:.3f}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":  # (Dask's worker processes are spawned: they import this file)
    main()
