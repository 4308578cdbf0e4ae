"""``swarmpc campaign``: many random, reproducible scenarios no one tuned for, per formulation and N.

- :mod:`.generator`: the scenario of trial (seed, N, trial) (starts, reference, obstacles).
- :mod:`.kinds`: ``--kind follow | swap | transitions``; the goal kinds' geometry, success and arrival time.
- :mod:`.runner`: flying trials and each trial's figures, including the success definition (no
  separation or obstacle violation at any step, and mean distance to the reference over the last
  third below ``1 m + 1.4 r_ag sqrt(N)``); the submit / wait loop every backend shares.
- :mod:`.backends`: where trials run (``local`` process pool, ``dask`` cluster).
- :mod:`.store`: the folder on disk (campaign.json, trials.csv appended and synced per trial).
- :mod:`.engine`: running, resuming and merging campaigns; :mod:`.cli`: the ``swarmpc campaign`` command.
- :mod:`.summary`: trials.csv, summary.csv and the printed table; summary.png is drawn by
  :mod:`swarmpc.viz.campaign`.

Output folder: ``trials.csv``, ``summary.csv``, ``summary.png``, ``campaign.json`` (the command's
parameters, shard, code version, machine, backend, elapsed time) and
``failures/<formulation>-nNN-tTTT.toml``, the scenario of every failed trial, re-runnable with
``swarmpc run``. docs/campaigns.md describes running on a cluster, shards and resuming.
"""

import importlib

#: public name -> the module that defines it (imported on first use: ``swarmpc --help`` stays fast)
_HOME = {
    "BACKENDS": "backends", "BackendError": "backends",
    "merge_campaigns": "engine", "resume_campaign": "engine", "run_campaign": "engine",
    "Conditions": "generator", "DEFAULT_DURATION": "generator", "FORMULATIONS": "generator",
    "TrialSpec": "generator", "make_scenario": "generator", "scenario_data": "generator",
    "GOAL_KINDS": "kinds", "KINDS": "kinds", "KIND_DURATION": "kinds", "arrival_time": "kinds",
    "goal_scenario_data": "kinds",
    "TIMING_COLUMNS": "runner", "TRIAL_COLUMNS": "runner", "campaign_specs": "runner", "run_trial": "runner",
    "run_trials": "runner", "tail_bound": "runner",
    "Plan": "store", "StoreError": "store",
    "SUMMARY_COLUMNS": "summary", "format_cell": "summary", "format_markdown": "summary", "format_table": "summary",
    "read_csv": "summary", "read_trials": "summary", "summarize": "summary", "write_csv": "summary",
}
__all__ = sorted(_HOME)


def __getattr__(name: str):
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
    globals()[name] = value
    return value
