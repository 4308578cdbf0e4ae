"""``swarmpc campaign`` on a small grid: outputs, reproducibility, single-trial re-runs,
parallel == serial, the generator's placement rules, and bad arguments."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from swarmpc.campaign import (
    SUMMARY_COLUMNS, TIMING_COLUMNS, TRIAL_COLUMNS, TrialSpec, format_cell, make_scenario, read_csv, read_trials,
    run_trial, scenario_data, summarize,
)
from swarmpc.campaign import generator as gen
from swarmpc.cli import main
from swarmpc.reference import Reference
from swarmpc.scenario import load_scenario
from swarmpc.scenario.schema import SAFE_MARGIN, SAFE_MARGIN_GROWTH

GRID = ["--agents", "2,3", "--trials", "2", "--duration", "3", "--seed", "7", "--quiet"]
N_ROWS = 2 * 2 * 2  # formulations x agents x trials


def _campaign(out, *extra) -> int:
    return main(["campaign", *GRID, "--out", str(out), *extra])


def _without_timing(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def parallel_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("campaign") / "parallel"
    assert _campaign(out, "--workers", "2") == 0
    return out


def test_outputs(parallel_run, capsys):
    out = parallel_run
    for name in ("trials.csv", "summary.csv", "summary.png", "campaign.json"):
        assert (out / name).is_file(), name
    assert not (out / "trials.partial.csv").exists()
    rows = read_csv(out / "trials.csv")
    assert len(rows) == N_ROWS
    assert tuple(rows[0]) == TRIAL_COLUMNS
    assert [(r["formulation"], r["agents"], r["trial"]) for r in rows] == [
        (f, n, t) for f in ("paper", "safe") for n in ("2", "3") for t in ("0", "1")]
    assert all(r["error"] == "" for r in rows)
    for r in rows:  # success follows the stated definition
        ok = (int(r["separation_violation_steps"]) == 0 and int(r["obstacle_violation_steps"]) == 0
              and float(r["tail_distance"]) < float(r["tail_bound"]))
        assert (r["success"] == "true") == ok
        assert math.isclose(float(r["tail_bound"]), 1.0 + 1.4 * 0.3 * math.sqrt(int(r["agents"])), rel_tol=1e-9)
    summary = read_csv(out / "summary.csv")
    assert tuple(summary[0]) == SUMMARY_COLUMNS and len(summary) == 4
    for s in summary:
        group = [r for r in rows if (r["formulation"], r["agents"]) == (s["formulation"], s["agents"])]
        assert int(s["successes"]) == sum(r["success"] == "true" for r in group)
        assert float(s["min_separation"]) == min(float(r["min_separation"]) for r in group)
    failures = {p.stem for p in (out / "failures").glob("*.toml")} if (out / "failures").is_dir() else set()
    expected = {f"{r['formulation']}-n{int(r['agents']):02d}-t{int(r['trial']):03d}" for r in rows
                if r["success"] != "true"}
    assert failures == expected
    again = summarize(read_trials(out / "trials.csv"))  # the summary can be recomputed from trials.csv alone
    assert len(again) == len(summary)
    for new, old in zip(again, summary):
        for key, value in new.items():
            if isinstance(value, float):
                assert math.isclose(value, float(old[key]), rel_tol=1e-8), key
            else:
                assert format_cell(value) == old[key], key
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["seed"] == 7 and meta["agents"] == [2, 3] and meta["workers"] == 2


def test_serial_equals_parallel_and_same_seed_reproduces(parallel_run, tmp_path):
    serial = tmp_path / "serial"
    assert _campaign(serial, "--workers", "1") == 0
    a, b = read_csv(parallel_run / "trials.csv"), read_csv(serial / "trials.csv")
    assert _without_timing(a) == _without_timing(b)
    assert read_csv(parallel_run / "summary.csv")[0]["success_rate"] == read_csv(serial / "summary.csv")[0][
        "success_rate"]


def test_trial_rerun_alone_gives_the_same_figures(parallel_run, tmp_path):
    rows = read_csv(parallel_run / "trials.csv")
    row = next(r for r in rows if (r["formulation"], r["agents"], r["trial"]) == ("safe", "3", "1"))
    alone = run_trial(TrialSpec("safe", 3, 1, 7, 3.0))
    assert {k: format_cell(v) for k, v in alone.items() if k not in TIMING_COLUMNS} == {
        k: v for k, v in row.items() if k not in TIMING_COLUMNS}
    # a failed trial's scenario file re-runs with 'swarmpc run' and gives the same safety figures
    failed = sorted((parallel_run / "failures").glob("*.toml")) if (parallel_run / "failures").is_dir() else []
    if not failed:
        pytest.skip("no failed trial in the small grid")
    path = failed[0]
    form, n, t = path.stem.split("-")
    row = next(r for r in rows if (r["formulation"], r["agents"], r["trial"]) == (form, str(int(n[1:])),
                                                                                  str(int(t[1:]))))
    assert main(["run", str(path), "--out", str(tmp_path / "rerun"), "--no-plots", "--quiet"]) == 0
    metrics = json.loads((tmp_path / "rerun" / "metrics.json").read_text())
    assert format_cell(metrics["min_separation"]) == row["min_separation"]
    assert str(metrics["collisions"]) == row["separation_violation_steps"]


CASES = [(seed, n, trial) for seed in (0, 3) for n in (1, 3, 5, 10, 20) for trial in range(8)]


@pytest.mark.parametrize("formulation", ["paper", "safe"])
def test_formulation_gets_its_own_tightening_defaults(formulation):
    sc = make_scenario(TrialSpec(formulation, 5, 0, 0))
    assert sc.avoidance.formulation.value == formulation
    assert "margin" not in scenario_data(0, 5, 0, formulation=formulation)["avoidance"]
    expected = (SAFE_MARGIN, SAFE_MARGIN_GROWTH) if formulation == "safe" else (0.0, 0.0)
    assert (sc.avoidance.margin, sc.avoidance.margin_growth) == expected


def test_generated_scenarios_follow_the_placement_rules():
    kinds, counts = set(), set()
    for seed, n, trial in CASES:
        sc = make_scenario(TrialSpec("safe", n, trial, seed))  # validated by parse_scenario
        assert scenario_data(seed, n, trial) == scenario_data(seed, n, trial)  # reproducible
        r_ag = sc.vehicle.radius
        starts = np.array([a.start for a in sc.agents])
        assert starts.shape == (n, 3)
        assert np.all(starts[:, 2] <= 0.0) and np.all(starts[:, 2] >= -gen.BOX_HEIGHT)
        for i in range(n):
            for j in range(i):
                assert np.linalg.norm(starts[i] - starts[j]) >= gen.MIN_SPACING
                assert np.linalg.norm(starts[i, :2] - starts[j, :2]) >= 2 * r_ag + 0.05
        kinds.add(sc.reference.type)
        counts.add(len(sc.obstacles))
        assert len(sc.obstacles) <= 3
        ref = Reference(sc.reference)
        t = np.linspace(*gen.OBSTACLE_TIME_RANGE, 301)
        path = ref.position(t)
        for m, obs in enumerate(sc.obstacles):
            c = np.array(obs.center)
            assert 0.5 <= obs.radius <= 1.0
            # on the reference path (within the stated offsets), ahead of the swarm
            assert np.min(np.linalg.norm(path - c, axis=1)) <= math.hypot(gen.OBSTACLE_LATERAL,
                                                                          gen.OBSTACLE_VERTICAL) + 1e-6
            # not overlapping the starts, nor the other obstacles
            assert np.min(np.linalg.norm(starts - c, axis=1)) >= obs.radius + r_ag + gen.START_CLEARANCE
            for other in sc.obstacles[:m]:
                assert np.linalg.norm(c - np.array(other.center)) >= obs.radius + other.radius + 4 * r_ag
    assert kinds == {"line", "spiral"}
    assert counts == {0, 1, 2, 3}
    assert scenario_data(0, 5, 0) != scenario_data(0, 5, 1) != scenario_data(1, 5, 0)


def test_failure_file_is_the_trial_scenario(tmp_path):
    spec = TrialSpec("paper", 3, 2, 0, 4.0)
    from swarmpc.scenario import scenario_to_toml

    path = tmp_path / "s.toml"
    path.write_text(scenario_to_toml(make_scenario(spec)), encoding="utf-8")
    assert load_scenario(path) == make_scenario(spec)


@pytest.mark.parametrize("args, needle", [
    (["--agents", "0"], "--agents"),
    (["--agents", "3,x"], "--agents"),
    (["--agents", ""], "--agents"),
    (["--trials", "-1"], "--trials"),
    (["--trials", "0"], "--trials"),
    (["--trials", "many"], "--trials"),
    (["--duration", "nan"], "--duration"),
    (["--workers", "1.5"], "--workers"),
    (["--formulation", "paper,fast"], "--formulation"),
    (["--workers", "0"], "--workers"),
    (["--duration", "0"], "--duration"),
    (["--seed", "-1"], "--seed"),
    (["--kind", "orbit"], "--kind"),
    (["--kind", ""], "--kind"),
    (["--kind", "swap,follow"], "--kind"),
    (["--no-crossing-rule"], "--no-crossing-rule"),  # follow trials never use it
    (["--kind", "follow", "--no-crossing-rule"], "--no-crossing-rule"),
    (["--kind", "swap", "--duration", "-3"], "--duration"),
])
def test_bad_arguments_exit_2_with_one_line(tmp_path, capsys, args, needle):
    out = tmp_path / "out"
    rc = main(["campaign", "--agents", "2", "--trials", "1", "--quiet", "--out", str(out), *args])
    captured = capsys.readouterr()
    assert rc == 2
    assert captured.err.startswith("swarmpc: error: ") and captured.err.count("\n") == 1
    assert needle in captured.err and "Traceback" not in captured.err
    assert captured.out == "" and not out.exists()


def test_conditions_add_wind_and_imperfect_links_without_changing_geometry(tmp_path):
    from swarmpc.campaign import Conditions, scenario_data

    calm = scenario_data(0, 3, 1)
    rough = scenario_data(0, 3, 1, conditions=Conditions("moderate", 2.0, 0.1, 1, 0.2))
    assert "wind" not in calm and "communication" not in calm
    assert rough["agents"] == calm["agents"] and rough["obstacles"] == calm["obstacles"]
    assert rough["wind"]["turbulence"] == "moderate"
    assert abs(np.hypot(*rough["wind"]["mean"][:2]) - 2.0) < 1e-12
    assert rough["communication"]["delay_steps"] == 1 and rough["communication"]["loss"] == 0.2
    out = tmp_path / "rough"
    rc = main(["campaign", "--agents", "2", "--trials", "1", "--duration", "2", "--formulation", "safe",
               "--turbulence", "moderate", "--wind-speed", "2", "--delay", "1", "--loss", "0.2",
               "--workers", "1", "--quiet", "--out", str(out)])
    assert rc == 0
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["conditions"] == {"turbulence": "moderate", "wind_speed": 2.0, "drag": 0.1,
                                  "delay_steps": 1, "loss": 0.2, "burst_length": 1.0, "delay_jitter_steps": 0}


@pytest.mark.parametrize("kind", ["follow", "swap"])
def test_safe_trials_in_gusts_get_the_tightening_sized_for_them(kind):
    from swarmpc.campaign import Conditions
    from swarmpc.scenario.schema import GUST_MARGIN_GROWTH, SAFE_MARGIN_GROWTH

    def growth(formulation, turbulence, overrides=()):
        spec = TrialSpec(formulation, 4, 0, 0, 5.0, Conditions(turbulence), tuple(overrides), kind=kind)
        return make_scenario(spec).avoidance.margin_growth

    assert growth("safe", "none") == SAFE_MARGIN_GROWTH
    assert [growth("safe", level) for level in ("light", "moderate", "severe")] == \
        [GUST_MARGIN_GROWTH[level] for level in ("light", "moderate", "severe")]
    assert SAFE_MARGIN_GROWTH < GUST_MARGIN_GROWTH["light"] <= GUST_MARGIN_GROWTH["moderate"] < GUST_MARGIN_GROWTH["severe"]
    assert growth("paper", "moderate") == 0.0  # the paper's method as published: no tightening
    assert growth("safe", "moderate", [("avoidance", "margin_growth", 0.001)]) == 0.001  # --set wins


@pytest.mark.parametrize("flag,value", [("--turbulence", "gale"), ("--loss", "1.0"), ("--delay", "-1")])
def test_bad_conditions_exit_2(tmp_path, capsys, flag, value):
    rc = main(["campaign", "--agents", "2", "--trials", "1", flag, value, "--out", str(tmp_path / "x")])
    assert rc == 2
    assert flag in capsys.readouterr().err


def test_set_overrides_a_key_in_every_trial(tmp_path):
    out = tmp_path / "set"
    rc = main(["campaign", "--agents", "2", "--trials", "1", "--duration", "1", "--formulation", "safe",
               "--set", "planar_mpc.thrust_compensation=true", "--workers", "1", "--quiet", "--out", str(out)])
    assert rc == 0
    assert json.loads((out / "campaign.json").read_text())["overrides"] == [
        ["planar_mpc", "thrust_compensation", True]
    ]
    spec = gen.TrialSpec("safe", 2, 0, 0, 1.0, overrides=(("planar_mpc", "thrust_compensation", True),))
    assert gen.make_scenario(spec).planar_mpc.thrust_compensation


def test_bad_set_exits_2(tmp_path, capsys):
    rc = main(["campaign", "--agents", "2", "--trials", "1", "--set", "nokey", "--out", str(tmp_path / "x")])
    assert rc == 2 and "--set" in capsys.readouterr().err
