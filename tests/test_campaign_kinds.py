"""``swarmpc campaign --kind swap | transitions``: the trials' geometry (reproducible, spaced), the
crossing rule they switch on, the arrival metric and success on constructed trajectories, a tiny
swap campaign through the command line (resumed, sharded over the local pool and Dask, merged),
and the options they refuse."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from swarmpc.campaign import TRIAL_COLUMNS, TrialSpec, make_scenario, read_csv, scenario_data, summarize
from swarmpc.campaign import kinds
from swarmpc.campaign.kinds import arrival_time, goal_columns, goal_scenario_data, goals_of
from swarmpc.campaign.store import Plan, parameters_of
from swarmpc.cli import main

R_AG = 0.3  # m, the schema's default vehicle radius


def _geometry(kind, seed, n, trial, **kw):
    data = goal_scenario_data(kind, seed, n, trial, 30.0, "safe", **kw)
    centre = np.array(data["reference"]["position"])
    starts = np.array([a["start"] for a in data["agents"]])
    goals = centre + np.array([a["offset"] for a in data["agents"]])
    return data, starts, goals


def _pair_min(points):
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    return d[np.triu_indices(len(points), 1)].min()


@pytest.mark.parametrize("n", [2, 3, 8, 17, 32])
def test_swap_trials_put_agents_on_the_circle_with_antipodal_goals(n):
    radius = 2.0 + 0.25 * n
    seen = []
    for seed in (0, 5):
        for trial in range(4):
            data, starts, goals = _geometry("swap", seed, n, trial)
            assert data == _geometry("swap", seed, n, trial)[0]  # reproducible from (seed, N, trial)
            assert data["reference"]["type"] == "hover"
            centre = np.array(data["reference"]["position"])
            assert np.allclose(starts[:, 2], centre[2]) and np.allclose(goals[:, 2], centre[2])
            r_start = np.linalg.norm(starts[:, :2] - centre[:2], axis=1)
            assert np.all(np.abs(r_start - radius) <= kinds.SWAP_RADIAL_JITTER + 1e-12)
            assert np.allclose(np.linalg.norm(goals[:, :2] - centre[:2], axis=1), radius)
            # each goal lies opposite its start, up to the start's small angular jitter
            cos = np.sum((starts[:, :2] - centre[:2]) * (centre[:2] - goals[:, :2]), axis=1) / (r_start * radius)
            assert np.all(np.degrees(np.arccos(np.clip(cos, -1, 1))) <= 2.0 + 1e-9)
            assert _pair_min(starts) >= 2 * R_AG + kinds.START_EXTRA
            assert _pair_min(goals) >= 2 * R_AG + kinds.START_EXTRA
            seen.append(starts.round(9).tobytes())
    assert len(set(seen)) == len(seen)  # every trial jittered differently


@pytest.mark.parametrize("n", [2, 10, 30])
def test_transition_trials_keep_starts_and_goals_a_metre_apart_in_the_square(n):
    side = 1.0 + 1.5 * np.sqrt(n)
    seen = []
    for seed in (0, 2):
        for trial in range(4):
            data, starts, goals = _geometry("transitions", seed, n, trial)
            assert data == _geometry("transitions", seed, n, trial)[0]
            for points in (starts, goals):
                assert points.shape == (n, 3)
                assert _pair_min(points) >= 1.0
                assert np.all(np.abs(points[:, :2]) <= side / 2)
            seen.append((starts.round(9).tobytes(), goals.round(9).tobytes()))
    assert len(set(seen)) == len(seen)


def test_a_spacing_that_breaks_the_rule_is_refused():
    with pytest.raises(kinds.GeometryError, match="0.500 m apart"):
        kinds.check_spacing(np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [3.0, 0.0, 0.0]]), 0.7, "starts")


@pytest.mark.parametrize("kind", ["swap", "transitions"])
def test_goal_kinds_switch_the_crossing_rule_on_for_safe_only(kind):
    safe = make_scenario(TrialSpec("safe", 4, 0, 0, 30.0, kind=kind))
    off = make_scenario(TrialSpec("safe", 4, 0, 0, 30.0, kind=kind, crossing_rule=False))
    paper = make_scenario(TrialSpec("paper", 4, 0, 0, 30.0, kind=kind))
    assert safe.avoidance.crossing_rule and not off.avoidance.crossing_rule and not paper.avoidance.crossing_rule
    assert paper.avoidance.formulation.value == "paper" and paper.avoidance.margin == 0.0
    assert [a.start for a in safe.agents] == [a.start for a in off.agents] == [a.start for a in paper.agents]
    assert not safe.obstacles and safe.duration == 30.0
    _, starts, goals = _geometry(kind, 0, 4, 0)
    assert np.allclose(goals_of(safe), goals) and np.allclose([a.start for a in safe.agents], starts)


def test_follow_kind_is_the_original_trial():
    spec = TrialSpec("safe", 5, 3, 0, 12.0)
    assert spec.kind == "follow"
    sc = make_scenario(spec)
    assert sc.reference.type in ("line", "spiral") and not sc.avoidance.crossing_rule
    assert sc == make_scenario(TrialSpec("safe", 5, 3, 0, 12.0, kind="follow", crossing_rule=False))
    assert scenario_data(0, 5, 3)["agents"] == [{"start": list(a.start)} for a in sc.agents]


T = np.round(np.arange(0.0, 10.0 + 1e-9, 0.1), 10)  # s


def _trajectory():
    """Two agents: agent 0 on its goal from t = 3 s; agent 1 on its goal from t = 5 s, pushed
    0.5 m off it for 6.0 <= t < 6.5 s, back from 6.5 s."""
    goals = np.array([[0.0, 0.0, -2.0], [4.0, 0.0, -2.0]])
    pos = np.repeat(goals[None], len(T), axis=0).copy()
    pos[T < 3.0, 0, 0] = -1.0
    pos[T < 5.0, 1, 1] = 2.0
    pos[(T >= 6.0) & (T < 6.5), 1, 1] = 0.5
    pos[T == 7.0, 1, 1] = 0.3  # exactly on the tolerance: arrived
    return pos, goals


def test_arrival_is_when_all_agents_are_and_stay_within_the_tolerance():
    pos, goals = _trajectory()
    assert arrival_time(T, pos, goals) == pytest.approx(6.5)
    assert arrival_time(T, pos[T < 6.2], goals) is None  # one agent off its goal at the end
    assert arrival_time(T, pos, goals, tolerance=0.6) == pytest.approx(5.0)
    assert arrival_time(T, np.repeat(goals[None], len(T), axis=0), goals) == 0.0


def _result(pos, goals, radius=R_AG):
    centre = np.array([1.0, 0.0, -2.0])
    scenario = SimpleNamespace(reference=SimpleNamespace(position=tuple(centre)), vehicle=SimpleNamespace(radius=radius),
                               agents=[SimpleNamespace(offset=tuple(g - centre)) for g in goals])
    return SimpleNamespace(scenario=scenario, t=T, positions=pos)


def test_goal_success_needs_separation_no_obstacle_hit_and_arrival():
    pos, goals = _trajectory()
    cols = goal_columns(_result(pos, goals), 0)
    assert cols["success"] and cols["arrival_time_s"] == pytest.approx(6.5) and cols["agents_arrived"] == 2
    assert cols["min_separation"] == pytest.approx(np.linalg.norm(pos[:, 0] - pos[:, 1], axis=1).min())
    assert not goal_columns(_result(pos, goals), 1)["success"]  # an obstacle violation
    assert not goal_columns(_result(pos[T < 6.2], goals), 0)["success"]  # not arrived at the end
    close = pos.copy()
    close[20, 1] = close[20, 0] + [0.59, 0.0, 0.0]  # one step 0.59 m apart, below 2 r_ag
    bad = goal_columns(_result(close, goals), 0)
    assert bad["min_separation"] == pytest.approx(0.59) and not bad["success"]
    close[20, 1] = close[20, 0] + [0.6, 0.0, 0.0]  # exactly 2 r_ag is allowed
    assert goal_columns(_result(close, goals), 0)["success"]


def test_a_campaign_record_without_kind_is_a_follow_campaign():
    plan = Plan((3,), 2, 0, ("safe",), 12.0)
    old = {k: v for k, v in plan.parameters().items() if k not in ("kind", "crossing_rule")}
    assert parameters_of(old)["kind"] == "follow" and Plan.from_meta(old) == plan
    with pytest.raises(ValueError, match="kind"):
        Plan.from_meta({**plan.parameters(), "kind": "orbit"})


SWAP = ["campaign", "--kind", "swap", "--agents", "2,3", "--trials", "1", "--duration", "8", "--seed", "1",
        "--formulation", "safe", "--quiet"]


@pytest.fixture(scope="module")
def swap_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("swap") / "c"
    assert main([*SWAP, "--workers", "1", "--out", str(out)]) == 0
    return out


def test_tiny_swap_campaign_records_kind_arrival_and_success(swap_run, capsys):
    rows = read_csv(swap_run / "trials.csv")
    assert [(r["kind"], r["agents"]) for r in rows] == [("swap", "2"), ("swap", "3")]
    for r in rows:
        assert r["error"] == "" and r["tail_bound"] == ""
        arrived = r["arrival_time_s"] != ""
        assert (r["success"] == "true") == (float(r["min_separation"]) >= 2 * R_AG and arrived
                                            and r["obstacle_violation_steps"] == "0")
        assert (int(r["agents_arrived"]) == int(r["agents"])) == arrived
        if arrived:
            assert 0.0 < float(r["arrival_time_s"]) <= 8.0 and float(r["final_goal_error_max"]) <= 0.3
    assert any(r["success"] == "true" for r in rows)  # two or three agents swap within 8 s
    meta = json.loads((swap_run / "campaign.json").read_text())
    assert meta["kind"] == "swap" and meta["crossing_rule"] is True and meta["duration_s"] == 8.0
    summary = read_csv(swap_run / "summary.csv")
    for s, r in zip(summary, rows):
        assert s["kind"] == "swap" and s["arrived_trials"] == ("1" if r["arrival_time_s"] else "0")
        assert s["arrival_time_median_s"] == s["arrival_time_max_s"] == r["arrival_time_s"]
    # resuming takes the kind from campaign.json: --kind is refused, plain --resume runs nothing
    assert main(["campaign", "--resume", str(swap_run), "--kind", "follow", "--quiet"]) == 2
    assert "drop --kind" in capsys.readouterr().err
    assert main(["campaign", "--resume", str(swap_run), "--quiet"]) == 0
    assert "arrival s med/max" in capsys.readouterr().out
    assert read_csv(swap_run / "trials.csv") == rows


def test_swap_shards_on_local_and_dask_merge_into_the_same_campaign(swap_run, tmp_path):
    pytest.importorskip("distributed")
    one, two, merged = tmp_path / "one", tmp_path / "two", tmp_path / "merged"
    assert main([*SWAP, "--shard", "1/2", "--workers", "1", "--out", str(one)]) == 0
    assert main([*SWAP, "--shard", "2/2", "--backend", "dask", "--workers", "1", "--out", str(two)]) == 0
    assert main(["campaign", "merge", str(one), str(two), "--out", str(merged)]) == 0
    timing = ("planar_median_ms", "planar_p99_ms", "wall_time_s")
    strip = [{k: v for k, v in r.items() if k not in timing} for r in read_csv(merged / "trials.csv")]
    assert strip == [{k: v for k, v in r.items() if k not in timing} for r in read_csv(swap_run / "trials.csv")]
    assert json.loads((merged / "campaign.json").read_text())["kind"] == "swap"


def test_merge_refuses_shards_of_another_kind(tmp_path, capsys):
    from swarmpc.campaign import run_campaign

    def fake(spec):  # the figures do not matter here, only the records
        return {**dict.fromkeys(TRIAL_COLUMNS), "kind": spec.kind, "formulation": spec.formulation,
                "agents": spec.agents, "trial": spec.trial, "seed": spec.seed, "success": True, "error": "",
                "n_obstacles": 0, "separation_violation_steps": 0, "obstacle_violation_steps": 0}

    common = dict(agents=[2], trials=2, seed=0, formulations=["safe"], duration=1.0, progress=False, trial=fake)
    run_campaign(tmp_path / "a", shard=(1, 2), kind="swap", **common)
    run_campaign(tmp_path / "b", shard=(2, 2), kind="transitions", **common)
    assert main(["campaign", "merge", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "m")]) == 2
    assert "(kind)" in capsys.readouterr().err and not (tmp_path / "m").exists()
    summary = summarize([{**fake(s), "min_separation": 1.0, "arrival_time_s": 2.0 + s.trial}
                         for s in Plan((2,), 3, 0, ("safe",), 1.0, kind="swap").specs()])
    assert summary[0]["arrival_time_median_s"] == 3.0 and summary[0]["arrival_time_max_s"] == 4.0


def test_no_crossing_rule_is_recorded_and_flown(tmp_path):
    out = tmp_path / "off"
    assert main(["campaign", "--kind", "transitions", "--no-crossing-rule", "--agents", "2", "--trials", "1",
                 "--duration", "0.5", "--formulation", "safe", "--workers", "1", "--quiet", "--out", str(out)]) == 0
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["kind"] == "transitions" and meta["crossing_rule"] is False
    assert not make_scenario(Plan.from_meta(meta).specs()[0]).avoidance.crossing_rule
    assert read_csv(out / "trials.csv")[0]["kind"] == "transitions"


def test_goal_kinds_default_to_30_seconds(tmp_path, monkeypatch):
    import argparse

    import swarmpc.campaign.engine as engine
    from swarmpc.campaign import cli

    parser = argparse.ArgumentParser()
    cli.add_parser(parser.add_subparsers())
    seen = {}
    monkeypatch.setattr(engine, "run_campaign", lambda out, agents, trials, seed, forms, **kw: seen.update(kw) or [])
    for kind, duration in (("swap", 30.0), ("transitions", 30.0), ("follow", 12.0)):
        cli._start(parser.parse_args(["campaign", "--kind", kind, "--out", str(tmp_path / kind)]))
        assert seen["duration"] == duration and seen["kind"] == kind
        assert seen["crossing_rule"] == (kind != "follow")
    cli._start(parser.parse_args(["campaign", "--kind", "swap", "--duration", "5", "--out", str(tmp_path / "x")]))
    assert seen["duration"] == 5.0
