"""``swarmpc campaign``: many random, reproducible scenarios no one tuned for, per formulation and N.

- :mod:`.generator`: the scenario of trial (seed, N, trial) (starts, reference, obstacles).
- :mod:`.runner`: flying trials (serially or in worker processes) and each trial's figures,
  including the success definition (no separation or obstacle violation at any step, and mean
  distance to the reference over the last third below ``1 m + 1.4 r_ag sqrt(N)``).
- :mod:`.summary`: trials.csv, summary.csv and the printed table; summary.png is drawn by
  :mod:`swarmpc.viz.campaign`.

Output folder: ``trials.csv``, ``summary.csv``, ``summary.png``, ``campaign.json`` (the command's
parameters, code version, machine, elapsed time) and ``failures/<formulation>-nNN-tTTT.toml``, the
scenario of every failed trial, re-runnable with ``swarmpc run``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import shutil
import subprocess
import time
from collections.abc import Sequence
from pathlib import Path

from ..scenario import scenario_to_toml
from ..viz.campaign import plot_summary
from .generator import DEFAULT_DURATION, FORMULATIONS, Conditions, TrialSpec, make_scenario, scenario_data
from .runner import TIMING_COLUMNS, TRIAL_COLUMNS, campaign_specs, run_trial, run_trials, tail_bound
from .summary import (
    SUMMARY_COLUMNS, format_cell, format_markdown, format_table, read_csv, read_trials, summarize,
    write_csv,
)

__all__ = [
    "Conditions", "DEFAULT_DURATION", "FORMULATIONS", "SUMMARY_COLUMNS", "TIMING_COLUMNS", "TRIAL_COLUMNS", "TrialSpec",
    "campaign_specs", "format_cell", "format_markdown", "format_table", "make_scenario", "read_csv", "read_trials",
    "run_campaign", "run_trial", "run_trials", "scenario_data", "summarize", "tail_bound",
]


def _code_version() -> dict:
    root = Path(__file__).resolve().parents[3]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10)
        return {"package": str(Path(__file__).resolve().parents[1]), "commit": head.stdout.strip() or None,
                "modified_files": [line[3:] for line in dirty.stdout.splitlines()]}
    except (OSError, subprocess.SubprocessError):
        return {"package": str(Path(__file__).resolve().parents[1]), "commit": None, "modified_files": []}


def run_campaign(out: Path, agents: Sequence[int], trials: int, seed: int, formulations: Sequence[str],
                 duration: float = DEFAULT_DURATION, workers: int = 1, progress: bool = True,
                 conditions: Conditions = Conditions(), overrides: tuple = ()) -> list[dict]:
    """Fly every trial, write the output folder, return the summary rows."""
    specs = campaign_specs(agents, trials, seed, formulations, duration, conditions, overrides)
    code = _code_version()  # before the run: the code the workers (forked below) execute
    out.mkdir(parents=True, exist_ok=True)
    failures = out / "failures"
    if failures.is_dir():  # left from an earlier campaign in this folder
        for old in failures.glob("*.toml"):
            old.unlink()
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), desc="campaign", unit="trial")
    partial = out / "trials.partial.csv"
    fh = partial.open("w", encoding="utf-8")
    fh.write(",".join(TRIAL_COLUMNS) + "\n")
    fh.flush()

    def on_row(spec: TrialSpec, row: dict) -> None:
        fh.write(",".join(format_cell(row.get(c)).replace(",", ";") for c in TRIAL_COLUMNS) + "\n")
        fh.flush()
        if bar is not None:
            bar.update(1)
            if not row["success"]:
                bar.set_postfix_str(f"last failure {spec.label}")

    t0 = time.perf_counter()
    try:
        rows = run_trials(specs, workers=workers, on_row=on_row)
    finally:
        fh.close()
        if bar is not None:
            bar.close()
    elapsed = time.perf_counter() - t0
    write_csv(out / "trials.csv", TRIAL_COLUMNS, rows)
    partial.unlink()
    failed = [spec for spec, row in zip(specs, rows) if not row["success"]]
    if failed:
        failures.mkdir(exist_ok=True)
        for spec in failed:
            (failures / f"{spec.label}.toml").write_text(scenario_to_toml(make_scenario(spec)), encoding="utf-8")
    elif failures.is_dir() and not any(failures.iterdir()):
        shutil.rmtree(failures)
    summary = summarize(rows)
    write_csv(out / "summary.csv", SUMMARY_COLUMNS, summary)
    plot_summary(summary, out / "summary.png", 2.0 * make_scenario(specs[0]).vehicle.radius)
    meta = {
        "agents": list(agents), "trials": trials, "seed": seed, "formulations": list(formulations),
        "duration_s": duration, "conditions": dataclasses.asdict(conditions),
        "overrides": [list(o) for o in overrides], "workers": workers, "elapsed_s": elapsed, "failed_trials": len(failed),
        "machine": {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
                    "python": platform.python_version()},
        "code": code,
    }
    (out / "campaign.json").write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return summary
