"""Where a campaign runs and how it survives: the local pool, Dask (a LocalCluster on loopback and a
running scheduler), shards merged, a campaign killed with SIGKILL and resumed, trials that raise,
and the bad inputs that must stop before anything runs or is written."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from swarmpc.campaign import TIMING_COLUMNS, TrialSpec, read_csv, run_campaign, run_trial
from swarmpc.campaign.store import read_rows
from swarmpc.cli import main

GRID = ["--agents", "2,3", "--trials", "2", "--duration", "3", "--seed", "7", "--quiet"]
N_ROWS = 8  # formulations x agents x trials


def _campaign(out, *extra) -> int:
    return main(["campaign", *GRID, "--out", str(out), *extra])


def _figures(rows):
    """Rows without the columns that time the machine."""
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


def _keys(rows):
    return [(r["formulation"], r["agents"], r["trial"]) for r in rows]


def _failures(folder):
    return sorted(p.name for p in (folder / "failures").glob("*.toml")) if (folder / "failures").is_dir() else []


def _children():
    """Processes this one started that still run (Python's own resource tracker aside)."""
    import psutil

    return [p for p in psutil.Process().children(recursive=True) if p.is_running()
            and p.status() != psutil.STATUS_ZOMBIE and "resource_tracker" not in " ".join(p.cmdline())]


@pytest.fixture(scope="module")
def through(tmp_path_factory):
    """The 8-trial campaign run through on the local pool: the rows every other way must give."""
    out = tmp_path_factory.mktemp("through") / "local"
    assert _campaign(out, "--workers", "2") == 0
    rows = read_csv(out / "trials.csv")
    assert len(rows) == N_ROWS and all(r["error"] == "" for r in rows)
    return out


def test_dask_local_cluster_gives_the_same_rows_and_stops(through, tmp_path):
    out = tmp_path / "dask"
    assert _campaign(out, "--backend", "dask", "--workers", "2") == 0
    assert _figures(read_csv(out / "trials.csv")) == _figures(read_csv(through / "trials.csv"))
    assert _failures(out) == _failures(through)
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["complete"] and meta["runs"][0]["backend"]["backend"] == "dask"
    deadline = time.monotonic() + 10.0
    while _children() and time.monotonic() < deadline:  # the cluster's processes are gone
        time.sleep(0.1)
    assert _children() == []


def test_running_scheduler_runs_a_shard(through, tmp_path):
    import logging

    import dask
    import distributed

    out = tmp_path / "remote"
    with dask.config.set({"temporary-directory": str(tmp_path)}), distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, host="127.0.0.1", dashboard_address="127.0.0.1:0",
            silence_logs=logging.ERROR) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        assert _campaign(out, "--scheduler", cluster.scheduler_address, "--shard", "2/4") == 0
    rows = read_csv(out / "trials.csv")
    assert _figures(rows) == _figures(read_csv(through / "trials.csv")[1::4])
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["shard"] == [2, 4] and meta["runs"][0]["backend"]["workers"] == 1


def test_shards_merged_give_the_same_campaign(through, tmp_path):
    one, two, merged = tmp_path / "shard1", tmp_path / "shard2", tmp_path / "merged"
    assert _campaign(one, "--shard", "1/2", "--workers", "1") == 0
    assert _campaign(two, "--shard", "2/2", "--workers", "1") == 0
    a, b = read_csv(one / "trials.csv"), read_csv(two / "trials.csv")
    assert len(a) + len(b) == N_ROWS and not set(_keys(a)) & set(_keys(b))
    assert main(["campaign", "merge", str(one), str(two), "--out", str(merged)]) == 0
    assert _figures(read_csv(merged / "trials.csv")) == _figures(read_csv(through / "trials.csv"))
    assert _failures(merged) == _failures(through)
    for name in ("summary.csv", "summary.png", "campaign.json"):
        assert (merged / name).is_file()
    assert [(s["successes"], s["min_separation"]) for s in read_csv(merged / "summary.csv")] == [
        (s["successes"], s["min_separation"]) for s in read_csv(through / "summary.csv")]
    meta = json.loads((merged / "campaign.json").read_text())
    assert meta["complete"] and [m["shard"] for m in meta["merged_from"]] == [[1, 2], [2, 2]]


def test_killed_campaign_resumes_without_running_a_trial_twice(through, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "swarmpc.cli", "campaign", *GRID, "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "trials.csv").exists() and len(read_csv(out / "trials.csv")) >= 2:
                break
            time.sleep(0.002)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    before = read_rows(out / "trials.csv", "test")  # complete rows (a line cut by the kill left out)
    assert 2 <= len(before) < N_ROWS, "the campaign ended before it could be killed"
    assert not (out / "summary.csv").exists()
    assert not json.loads((out / "campaign.json").read_text())["complete"]
    failed_before = {f"{r['formulation']}-n{int(r['agents']):02d}-t{int(r['trial']):03d}.toml" for r in before
                     if r["success"] != "true"}
    assert failed_before <= set(_failures(out))  # each failed trial's scenario is there with its row
    with (out / "trials.csv").open("a", encoding="utf-8") as fh:  # as if killed while writing a row
        fh.write("safe,3,1,7,line,2,3")

    assert main(["campaign", "--resume", str(out), "--workers", "1", "--quiet"]) == 0
    after = read_csv(out / "trials.csv")
    assert _figures(after) == _figures(read_csv(through / "trials.csv"))
    assert _failures(out) == _failures(through)
    by_key = {k: r for k, r in zip(_keys(after), after)}
    assert all(by_key[k] == r for k, r in zip(_keys(before), before))  # kept as written: not run again
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["complete"] and meta["runs"][-1]["trials_run"] == N_ROWS - len(before)
    assert (out / "summary.csv").is_file()


def _raises_on_trial_1(spec: TrialSpec) -> dict:
    if spec.trial == 1:
        raise RuntimeError("rotor\nfailure")
    return run_trial(spec)


@pytest.mark.parametrize("workers", [1, 2])
def test_trial_that_raises_becomes_an_error_row(tmp_path, workers):
    out = tmp_path / "errors"
    summary = run_campaign(out, [2], 2, 7, ["safe"], duration=2.0, workers=workers, progress=False,
                           trial=_raises_on_trial_1)
    rows = read_csv(out / "trials.csv")
    assert _keys(rows) == [("safe", "2", "0"), ("safe", "2", "1")]
    assert rows[0]["error"] == "" and rows[0]["min_separation"] != ""
    assert rows[1]["success"] == "false" and rows[1]["error"].startswith("RuntimeError: rotor failure")
    assert "(test_campaign_backends.py:" in rows[1]["error"]  # where it was raised, also in a worker
    assert rows[1]["min_separation"] == "" and rows[1]["n_obstacles"] != ""
    assert "safe-n02-t001.toml" in _failures(out)
    assert summary[0]["errors"] == 1 and summary[0]["trials"] == 2


def test_trial_whose_scenario_cannot_be_built_is_an_error_row():
    row = run_trial(TrialSpec("safe", 2, 0, 7, 2.0, overrides=(("simulation", "no_such_key", 1),)))
    assert row["success"] is False and "no_such_key" in row["error"] and row["min_separation"] is None


def _one_line_error(capsys, needle):
    err = capsys.readouterr().err
    assert err.startswith("swarmpc: error: ") and err.count("\n") == 1, err
    assert needle in err and "Traceback" not in err


@pytest.mark.parametrize("args, needle", [
    (["--backend", "ray"], "--backend"),
    (["--backend", "local", "--scheduler", "tcp://127.0.0.1:8786"], "--scheduler"),
    (["--scheduler", "localhost"], "--scheduler"),
    (["--scheduler", "tcp://127.0.0.1:1"], "connection refused"),
    (["--shard", "0/2"], "--shard"),
    (["--shard", "3/2"], "--shard"),
    (["--shard", "a/b"], "--shard"),
    (["--shard", "2"], "--shard"),
    (["--shard", "9/9"], "no trials"),
])
def test_bad_backend_or_shard_exits_2_and_writes_nothing(tmp_path, capsys, args, needle):
    out = tmp_path / "out"
    assert _campaign(out, *args) == 2
    _one_line_error(capsys, needle)
    assert not out.exists()


def test_bad_folders_exit_2_and_write_nothing(through, tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    for argv, needle in [
        (["--resume", str(empty)], "not a campaign folder"),
        (["--resume", str(tmp_path / "missing")], "not a campaign folder"),
        (["--resume", str(through), "--agents", "3"], "drop --agents"),
        ([*GRID, "--out", str(through)], "already holds a campaign"),
    ]:
        assert main(["campaign", *argv]) == 2
        _one_line_error(capsys, needle)
    assert list(empty.iterdir()) == [] and not (tmp_path / "missing").exists()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert _campaign(blocker / "out") == 2
    _one_line_error(capsys, "not a folder")
    assert main(["campaign", "merge", str(through), "--out", str(blocker / "out")]) == 2
    _one_line_error(capsys, "not a folder")
    (empty / "notes.txt").write_text("keep")
    for argv, needle in [(["merge", str(through), "--out", str(empty)], "not empty"),
                         ([*GRID, "--out", str(empty)], "not empty")]:
        assert main(["campaign", *argv]) == 2
        _one_line_error(capsys, needle)
    assert [p.name for p in empty.iterdir()] == ["notes.txt"]


def test_merge_refuses_other_parameters_code_or_missing_trials(through, tmp_path, capsys):
    other = tmp_path / "seed8"
    assert main(["campaign", *GRID[:-3], "--seed", "8", "--quiet", "--shard", "2/2", "--out", str(other)]) == 0
    half = tmp_path / "half"
    assert _campaign(half, "--shard", "1/2", "--workers", "1") == 0
    changed = tmp_path / "changed"
    shutil.copytree(half, changed)
    meta = json.loads((changed / "campaign.json").read_text())
    meta["code"]["fingerprint"] = "0" * 64
    (changed / "campaign.json").write_text(json.dumps(meta))
    out = tmp_path / "merged"
    listing = {p: sorted(os.listdir(p)) for p in (half, changed, other)}
    for dirs, needle in [
        ([half, other], "other campaign parameters"),
        ([half, changed], "other swarmpc code"),
        ([half], "in none of the folders"),
        ([half, through], "is in both"),
        ([half, tmp_path], "not a campaign folder"),
    ]:
        assert main(["campaign", "merge", *map(str, dirs), "--out", str(out)]) == 2
        _one_line_error(capsys, needle)
        assert not out.exists()
    assert main(["campaign", "merge", str(half)]) == 2
    _one_line_error(capsys, "--out")
    assert {p: sorted(os.listdir(p)) for p in listing} == listing


def test_force_replaces_a_campaign_and_resume_refuses_it(tmp_path, capsys):
    out = tmp_path / "c"
    argv = ["campaign", "--agents", "2", "--trials", "1", "--duration", "1", "--formulation", "safe", "--workers", "1",
            "--quiet", "--out", str(out)]
    assert main(argv) == 0
    assert main(argv) == 2
    _one_line_error(capsys, "--resume")
    assert main(["campaign", "--resume", str(out), "--force"]) == 2
    _one_line_error(capsys, "drop --force")
    assert main([*argv, "--force"]) == 0
    assert len(json.loads((out / "campaign.json").read_text())["runs"]) == 1
