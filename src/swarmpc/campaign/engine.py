"""Running a campaign into its folder, resuming one, merging shards.

Every check that can fail (the folder, the backend, the scenario keys, for merge the inputs'
parameters and code) runs before the first trial and before anything is written. Then
campaign.json is written, each finished trial goes to trials.csv at once (:mod:`.store`), and
when the last trial is in, trials.csv is put in campaign order and summary.csv, summary.png and
the completed campaign.json are written. A trial that raises is an error row; the campaign goes on.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import platform
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from ..outputs import check_output_dir, prepare_output_dir
from ..scenario import scenario_to_toml
from .backends import Pool, check_backend, open_backend
from .generator import DEFAULT_DURATION, Conditions, TrialSpec, make_scenario
from .kinds import GOAL_KINDS, KINDS
from .runner import run_trial, run_trials
from .store import (
    Plan, StoreError, TrialLog, code_fingerprint, code_version, key_of, parameters_of, read_meta,
    read_rows, spec_key, write_json, write_rows,
)
from .summary import SUMMARY_COLUMNS, read_trials, summarize, write_csv

Trial = Callable[[TrialSpec], dict]


def _machine() -> dict:
    return {"host": platform.node(), "cpus": os.cpu_count(), "processor": platform.processor() or platform.machine(),
            "python": platform.python_version()}


def _label(key: tuple[str, int, int]) -> str:
    return f"{key[0]}-n{key[1]:02d}-t{key[2]:03d}"


def _is_campaign(folder: Path) -> bool:
    return (folder / "campaign.json").exists() or (folder / "trials.csv").exists()


def _write_failure(folder: Path, spec: TrialSpec) -> None:
    """failures/LABEL.toml, the trial's scenario (re-runnable with ``swarmpc run``); atomic."""
    try:
        text = scenario_to_toml(make_scenario(spec))
    except Exception:  # noqa: BLE001  (a trial whose scenario cannot be built has only its error row)
        return
    target = folder / "failures" / f"{spec.label}.toml"
    target.parent.mkdir(exist_ok=True)
    tmp = target.with_name(f".{target.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, target)


def _progress(plan: Plan, done: list[dict], enabled: bool):
    from tqdm import tqdm

    k, m = plan.shard
    bar = tqdm(total=len(plan.specs()), initial=len(done), desc="campaign" if m == 1 else f"shard {k}/{m}",
               unit="trial", disable=not enabled, smoothing=0.1)
    failed = sum(r["success"] != "true" for r in done)
    errors = sum(bool(r["error"]) for r in done)

    def update(row: dict) -> None:
        nonlocal failed, errors
        failed += not row["success"]
        errors += bool(row["error"])
        bar.set_postfix_str(f"failed {failed}" + (f", errors {errors}" if errors else ""), refresh=False)
        bar.update(1)

    update.close = bar.close  # type: ignore[attr-defined]
    if failed:
        bar.set_postfix_str(f"failed {failed}" + (f", errors {errors}" if errors else ""))
    return update


def _execute(out: Path, plan: Plan, meta: dict, backend: str, workers: int, scheduler: str | None,
             progress: bool, trial: Trial, force: bool = False) -> list[dict]:
    """Run the trials of ``plan`` that trials.csv lacks, then finish the folder. The backend is
    opened before anything is written (a scheduler that does not answer leaves no trace)."""
    done = [] if force else read_rows(out / "trials.csv", "--resume")
    have = {key_of(r) for r in done}
    todo = [s for s in plan.specs() if spec_key(s) not in have]
    idle = contextlib.nullcontext(Pool(None, {"backend": backend, "workers": 0}))  # nothing left to run
    with open_backend(backend, max(1, min(workers, len(todo))), scheduler) if todo else idle as pool:
        if force:
            prepare_output_dir(out, force=True)  # emptied now that the backend is up
        out.mkdir(parents=True, exist_ok=True)
        run = {"backend": pool.info, "machine": _machine(), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
               "trials_run": 0, "elapsed_s": None}
        meta["runs"] = [*meta.get("runs", []), run]
        meta["complete"] = False
        write_json(out / "campaign.json", meta)
        log = TrialLog(out / "trials.csv")
        update = _progress(plan, done, progress)

        def on_row(spec: TrialSpec, row: dict) -> None:
            if not row["success"]:
                _write_failure(out, spec)  # before the row: a row never lacks its scenario file
            log.append(row)
            run["trials_run"] += 1
            update(row)

        t0 = time.perf_counter()
        try:
            run_trials(todo, executor=pool.executor, on_row=on_row, trial=trial) if todo else None
        finally:
            log.close()
            update.close()
            run["elapsed_s"] = time.perf_counter() - t0
            write_json(out / "campaign.json", meta)  # (stopped early: what this run did, still incomplete)
    return _finish(out, plan, meta)


def _finish(out: Path, plan: Plan, meta: dict) -> list[dict]:
    """trials.csv in campaign order, the failure files matching its failed rows, the summary files."""
    by_key = {key_of(r): r for r in read_rows(out / "trials.csv", "--resume")}
    rows = [by_key[spec_key(s)] for s in plan.specs()]
    write_rows(out / "trials.csv", rows)
    failed = {_label(key_of(r)) for r in rows if r["success"] != "true"}
    folder = out / "failures"
    for spec in plan.specs():
        if spec.label in failed and not (folder / f"{spec.label}.toml").exists():
            _write_failure(out, spec)
    if folder.is_dir():
        for path in folder.glob("*.toml"):
            if path.stem not in failed:  # left by a trial that was re-run after a kill
                path.unlink()
        if not any(folder.iterdir()):
            folder.rmdir()
    summary = summarize(read_trials(out / "trials.csv"))
    write_csv(out / "summary.csv", SUMMARY_COLUMNS, summary)
    from ..viz.campaign import plot_summary

    plot_summary(summary, out / "summary.png", 2.0 * make_scenario(plan.specs()[0]).vehicle.radius)
    runs = meta.get("runs", [])
    meta.update(complete=True, failed_trials=len(failed), elapsed_s=sum(r.get("elapsed_s") or 0.0 for r in runs))
    write_json(out / "campaign.json", meta)
    return summary


def run_campaign(out: Path, agents: Sequence[int], trials: int, seed: int, formulations: Sequence[str],
                 duration: float = DEFAULT_DURATION, workers: int = 1, progress: bool = True,
                 conditions: Conditions = Conditions(), overrides: tuple = (), backend: str = "local",
                 scheduler: str | None = None, shard: tuple[int, int] = (1, 1), trial: Trial = run_trial,
                 force: bool = False, kind: str = "follow", crossing_rule: bool | None = None) -> list[dict]:
    """Fly every trial of the campaign (of shard ``k/m``: every m-th from the k-th) into ``out``,
    return the summary rows. ``out`` must be new or empty (resume a campaign in it instead), unless
    ``force``: then it is emptied once the backend is up, just before the first write. ``kind``: what
    the agents do (:mod:`.kinds`); ``crossing_rule``: whether a goal kind's safe trials use the
    crossing rule (default: yes for goal kinds; follow trials never do)."""
    if kind not in KINDS:
        raise StoreError(f"--kind {kind!r}: expected one of {', '.join(KINDS)}")
    crossing = kind in GOAL_KINDS if crossing_rule is None else bool(crossing_rule)
    if crossing and kind not in GOAL_KINDS:
        raise StoreError(f"the crossing rule is set by the goal kinds only ({', '.join(GOAL_KINDS)}), not by {kind}")
    plan = Plan(tuple(agents), trials, seed, tuple(formulations), float(duration), conditions, tuple(overrides),
                tuple(shard), kind, crossing)
    if _is_campaign(out) and not force:
        raise StoreError(f"--out {out}: already holds a campaign; continue it with --resume {out}, "
                         "or add --force to replace it")
    check_output_dir(out, force)
    if not 1 <= plan.shard[0] <= plan.shard[1] or not plan.specs():
        raise StoreError(f"--shard {plan.shard[0]}/{plan.shard[1]}: no trials in this shard "
                         f"(the campaign has {len(plan.all_specs())})")
    check_backend(backend, scheduler)
    for spec in dataclasses.replace(plan, trials=1, shard=(1, 1)).specs():
        make_scenario(spec)  # a trial the options make invalid is told now, not after the first trials
    meta = {**plan.parameters(), "shard": list(plan.shard), "workers": workers,
            "code": code_version(), "machine": _machine()}
    return _execute(out, plan, meta, backend, workers, scheduler, progress, trial, force)


def resume_campaign(out: Path, workers: int = 1, progress: bool = True, backend: str = "local",
                    scheduler: str | None = None, trial: Trial = run_trial) -> list[dict]:
    """Run the trials of the campaign in ``out`` that its trials.csv lacks, then write the summary."""
    meta = read_meta(out, "--resume")
    plan = Plan.from_meta(meta)
    if meta["code"]["fingerprint"] != code_fingerprint():
        raise StoreError(f"--resume {out}: its trials ran other swarmpc code (commit "
                         f"{meta['code'].get('commit') or 'unknown'}); resume with that version or start anew")
    wanted = {spec_key(s) for s in plan.specs()}
    rows = read_rows(out / "trials.csv", "--resume")
    stray = [key_of(r) for r in rows if key_of(r) not in wanted]
    other = next((r["kind"] for r in rows if r["kind"] != plan.kind), None)
    if other is not None:
        raise StoreError(f"--resume {out}: trials.csv has {other} trials, "
                         f"but campaign.json is a {plan.kind} campaign")
    if stray:
        raise StoreError(f"--resume {out}: trials.csv has trial {_label(stray[0])}, "
                         "which is not in this campaign's campaign.json")
    if not os.access(out, os.W_OK | os.X_OK):
        raise StoreError(f"--resume {out}: cannot write in this folder (permission denied)")
    check_backend(backend, scheduler)
    meta["workers"] = workers
    return _execute(out, plan, meta, backend, workers, scheduler, progress, trial)


def merge_campaigns(folders: Sequence[Path], out: Path) -> list[dict]:
    """Join shard folders of one campaign into ``out`` (every trial exactly once); summary rows."""
    metas = [read_meta(f, "merge") for f in folders]
    first, plan = folders[0], Plan.from_meta(metas[0])
    params = parameters_of(metas[0])
    for folder, meta in zip(folders[1:], metas[1:]):
        if parameters_of(meta) != params:
            diff = next(k for k in params if parameters_of(meta)[k] != params[k])
            raise StoreError(f"merge: {folder} has other campaign parameters than {first} ({diff})")
        if meta["code"]["fingerprint"] != metas[0]["code"]["fingerprint"]:
            raise StoreError(f"merge: {folder} ran other swarmpc code than {first} "
                             f"(commits {meta['code'].get('commit')} and {metas[0]['code'].get('commit')})")
    seen: dict[tuple, Path] = {}
    rows: dict[tuple, dict] = {}
    for folder in folders:
        for row in read_rows(folder / "trials.csv", "merge"):
            key = key_of(row)
            if key in seen:
                raise StoreError(f"merge: trial {_label(key)} is in both {seen[key]} and {folder}")
            seen[key], rows[key] = folder, row
    whole = dataclasses.replace(plan, shard=(1, 1))
    missing = [spec_key(s) for s in whole.specs() if spec_key(s) not in rows]
    if missing:
        raise StoreError(f"merge: {len(missing)} of {len(whole.specs())} trials are in none of the folders "
                         f"(e.g. {_label(missing[0])}); run the missing shards, or --resume the unfinished ones")
    if len(rows) > len(whole.specs()):
        raise StoreError("merge: a folder has trials that are not in the campaign's parameters")
    if _is_campaign(out) or any(out.resolve() == f.resolve() for f in folders):
        raise StoreError(f"--out {out}: already holds a campaign; choose a new folder")
    check_output_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    write_rows(out / "trials.csv", [rows[spec_key(s)] for s in whole.specs()])
    for key, row in rows.items():
        src = seen[key] / "failures" / f"{_label(key)}.toml"
        if row["success"] != "true" and src.exists():
            (out / "failures").mkdir(exist_ok=True)
            shutil.copyfile(src, out / "failures" / src.name)
    meta = {**params, "shard": [1, 1], "code": metas[0]["code"],
            "merged_from": [{"folder": str(f), "shard": m.get("shard"), "elapsed_s": m.get("elapsed_s")}
                            for f, m in zip(folders, metas)],
            "runs": [run for m in metas for run in m.get("runs", [])]}
    return _finish(out, whole, meta)
