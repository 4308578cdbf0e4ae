"""The command line: init, validate, --set / --duration, --version, help texts, output folders
(checked before any work, --force), the memory guard and the warnings after a run.

Bad input: exit 2, one line on stderr naming the problem, no traceback, nothing written.
"""

from __future__ import annotations

import argparse
import json
import os

import pytest

from swarmpc.cli import build_parser, main
from swarmpc.scenario import builtin_names, load_scenario, loads_scenario

BASE = ('name = "t"\nduration = 0.1\n[reference]\ntype = "line"\nstart = [0.0, 0.0, -1.0]\n'
        'velocity = [0.0, 0.0, 0.0]\n[[agents]]\nstart = [0.0, 0.0, 0.0]\n')


def scenario_file(tmp_path, text: str = BASE, name: str = "s.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def cli(capsys, *argv: str):
    rc = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def assert_usage_error(rc, out, err, *needles):
    assert rc == 2
    assert "Traceback" not in err
    assert err.startswith("swarmpc: error: ") and err.count("\n") == 1, f"not one line: {err!r}"
    for needle in needles:
        assert needle in err, f"{needle!r} not in {err!r}"
    assert out == ""


def files_under(path):
    return sorted(p.relative_to(path) for p in path.rglob("*"))


@pytest.fixture()
def no_simulation(monkeypatch):
    """Fail the test if a simulation is constructed (the checks must come first)."""
    import swarmpc.simulation

    def refuse(*_a, **_k):
        raise AssertionError("a simulation was started")

    monkeypatch.setattr(swarmpc.simulation.Simulation, "__init__", refuse)


# -- init, validate, --set, --duration, --version, help ------------------------------------
def test_init_writes_a_commented_scenario_that_loads(tmp_path, capsys):
    target = tmp_path / "my scenario.toml"
    rc, out, err = cli(capsys, "init", target)
    assert rc == 0 and err == "" and str(target) in out
    text = target.read_text(encoding="utf-8")
    scenario = loads_scenario(text)
    assert scenario.name == "my_scenario" and scenario.agents == load_scenario("case2").agents
    assert "# [wind]" in text and "# [communication]" in text and "# [[failures]]" in text


@pytest.mark.parametrize("builtin", builtin_names())
def test_init_from_every_builtin_loads(tmp_path, capsys, builtin):
    target = tmp_path / "x.toml"
    assert cli(capsys, "init", target, "--from", builtin)[0] == 0
    assert loads_scenario(target.read_text(encoding="utf-8")).reference == load_scenario(builtin).reference


def test_init_refuses_an_existing_file_unless_force(tmp_path, capsys):
    target = scenario_file(tmp_path, "keep me", "mine.toml")
    assert_usage_error(*cli(capsys, "init", target), "mine.toml", "exists", "--force")
    assert target.read_text(encoding="utf-8") == "keep me"
    assert cli(capsys, "init", target, "--force")[0] == 0
    loads_scenario(target.read_text(encoding="utf-8"))


@pytest.mark.parametrize("argv,needles", [
    (["--from", "case9"], ["case9", "not a built-in", "case1"]),
    (["--from", "case1", "--force"], []),
], ids=["unknown-builtin", "ok"])
def test_init_options(tmp_path, capsys, argv, needles):
    rc, out, err = cli(capsys, "init", tmp_path / "a.toml", *argv)
    if needles:
        assert_usage_error(rc, out, err, *needles)
        assert not (tmp_path / "a.toml").exists()
    else:
        assert rc == 0


@pytest.mark.parametrize("target,needles", [("x.txt", ["ending in .toml"]), ("blocker/x.toml", ["not a folder"])])
def test_init_refuses_bad_file_paths(tmp_path, capsys, target, needles):
    (tmp_path / "blocker").write_text("", encoding="utf-8")
    before = files_under(tmp_path)
    assert_usage_error(*cli(capsys, "init", tmp_path / target), *needles)
    assert files_under(tmp_path) == before


def test_validate_prints_steps_memory_and_wall_time_and_writes_nothing(tmp_path, capsys, no_simulation):
    os.chdir(tmp_path)
    rc, out, err = cli(capsys, "validate", "case1")
    assert rc == 0 and err == ""
    assert "1885 steps of 0.02 s" in out and "memory: recording ~" in out and "wall time: ~" in out
    assert files_under(tmp_path) == []


def test_run_dry_run_is_validate(tmp_path, capsys, no_simulation):
    out_dir = tmp_path / "out"
    rc, out, err = cli(capsys, "run", "case2", "--dry-run", "--out", out_dir)
    assert rc == 0 and "500 steps" in out and str(out_dir) in out
    assert not out_dir.exists()


def test_set_and_duration_change_the_scenario(capsys):
    rc, out, _ = cli(capsys, "validate", "case2", "--set", "planar_mpc.r=0.02", "--set", "wind.mean=[1.0, 0.0, 0.0]",
                     "--duration", "2")
    assert rc == 0 and "100 steps of 0.02 s (2 s)" in out
    from swarmpc.commands.run import override

    sc = override(load_scenario("case2"), sets=[("planar_mpc", "r", 0.02), ("wind", "mean", [1.0, 0.0, 0.0])],
                  duration=2.0)
    assert sc.planar_mpc.r == 0.02 and sc.wind.mean == (1.0, 0.0, 0.0) and sc.steps == 100


def test_set_reads_a_bare_word_as_a_string(capsys):
    rc, out, _ = cli(capsys, "validate", "case2", "--set", "simulation.integrator=rk4")
    assert rc == 0 and "plant rk4" in out


def test_set_formulation_moves_the_default_tightening():
    from swarmpc.commands.run import override

    sc = override(load_scenario("case1"), sets=[("avoidance", "formulation", "paper")])
    assert sc.avoidance.formulation.value == "paper" and sc.avoidance.margin == 0.0


@pytest.mark.parametrize("argv,needles", [
    (["--set", "planar_mpc.r"], ["--set", "TABLE.KEY=VALUE"]),
    (["--set", "r=1.0"], ["--set", "TABLE.KEY=VALUE"]),
    (["--set", "planar_mpc.r=abc"], ["planar_mpc.r", "valid number", "'abc'"]),
    (["--set", "planar_mpc.r=[1,"], ["--set", "TOML value"]),
    (["--set", "planar_mpc.colour=1"], ["planar_mpc.colour", "unknown key"]),
    (["--set", "nosuch.key=1"], ["no table [nosuch]", "planar_mpc"]),
    (["--set", "agents.start=[0.0, 0.0, 0.0]"], ["[[agents]]", "list of tables"]),
    (["--set", "planar_mpc.r=-1.0"], ["planar_mpc.r", "greater than 0"]),
    (["--duration", "-3"], ["--duration", ">= 0"]),
    (["--duration", "0"], ["--duration", "> 0"]),
    (["--duration", "10.01"], ["duration = 10.01 s is not a whole number of steps"]),
    (["--duration", "5000"], ["duration", "3600"]),
    (["--workers", "0"], ["--workers", "integer >= 1"]),
    (["--solver", "magic"], ["--solver", "magic"]),
], ids=lambda v: v if isinstance(v, str) else None)
def test_bad_run_options_exit_2_before_any_work(tmp_path, capsys, no_simulation, argv, needles):
    out_dir = tmp_path / "out"
    assert_usage_error(*cli(capsys, "run", "case2", "--out", out_dir, *argv), *needles)
    assert not out_dir.exists()


def test_version(capsys):
    assert main(["--version"]) == 0
    from swarmpc import __version__

    assert capsys.readouterr().out.strip() == f"swarmpc {__version__}"


def test_every_option_and_argument_has_help_text():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, command in sub.choices.items():
        for action in command._actions:
            assert action.help, f"swarmpc {name} {action.dest}: no help text"


def test_run_help_lists_the_builtins(capsys):
    assert main(["run", "--help"]) == 0
    out = capsys.readouterr().out
    for name in builtin_names():
        assert name in out


def test_unknown_command_is_one_line(capsys):
    assert main(["fly"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "fly" in err


# -- Table V only beside the paper's cases -------------------------------------------------
def test_paper_case_is_decided_by_what_is_flown_not_by_the_name():
    from swarmpc.commands.run import override
    from swarmpc.report import paper_case
    from swarmpc.scenario.loader import builtin_text

    assert paper_case(load_scenario("case1")) == "case1"
    assert paper_case(load_scenario("case2")) == "case2"
    renamed = loads_scenario(builtin_text("case2").replace('name = "case2"', 'name = "mine"'))
    assert paper_case(renamed) == "case2"  # the same flight under another name
    assert paper_case(override(load_scenario("case2"), preset="paper", solver="slsqp")) == "case2"
    named_like_it = loads_scenario(BASE.replace('name = "t"', 'name = "case2"'))
    assert paper_case(named_like_it) is None
    assert paper_case(override(load_scenario("case2"), duration=2.0)) is None
    assert paper_case(override(load_scenario("case1"), sets=[("wind", "mean", [1.0, 0.0, 0.0])])) is None


def test_report_of_a_scenario_named_like_a_paper_case_has_no_table_v(tmp_path, capsys):
    path = scenario_file(tmp_path, BASE.replace('name = "t"', 'name = "case2"'))
    rc, out, _ = cli(capsys, "run", path, "--out", tmp_path / "out", "--no-plots", "--quiet")
    assert rc == 0 and "Table V" not in out and "dist a0" in out


# -- output folders ----------------------------------------------------------------------
def test_an_existing_non_empty_out_is_refused_before_the_run(tmp_path, capsys, no_simulation):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "old.txt").write_text("old run", encoding="utf-8")
    assert_usage_error(*cli(capsys, "run", "case2", "--out", out_dir), "not empty", "--force")
    assert files_under(out_dir) == [out_dir.joinpath("old.txt").relative_to(out_dir)]


def test_force_replaces_the_old_folder(tmp_path, capsys):
    path = scenario_file(tmp_path)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "old.txt").write_text("old run", encoding="utf-8")
    assert cli(capsys, "run", path, "--out", out_dir, "--force", "--no-plots", "--quiet")[0] == 0
    assert not (out_dir / "old.txt").exists() and (out_dir / "trajectory.csv").is_file()
    assert not list(out_dir.glob(".partial-*"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "s.toml"]  # nothing written beside it


def test_a_run_that_fails_leaves_no_folder(tmp_path, capsys, monkeypatch):
    from swarmpc.result import SimulationResult

    def broken(self, folder):
        (folder / "half.csv").write_text("x", encoding="utf-8")
        raise OSError("disk full")

    monkeypatch.setattr(SimulationResult, "save", broken)
    rc, _, err = cli(capsys, "run", scenario_file(tmp_path), "--out", tmp_path / "out", "--no-plots", "--quiet")
    assert rc == 1 and err.count("\n") == 1 and "disk full" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.toml"]


def test_an_empty_existing_folder_is_used(tmp_path, capsys):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    assert cli(capsys, "run", scenario_file(tmp_path), "--out", out_dir, "--no-plots", "--quiet")[0] == 0
    assert (out_dir / "metrics.json").is_file()


def test_an_out_below_a_file_is_refused_before_the_run(tmp_path, capsys, no_simulation):
    (tmp_path / "blocker").write_text("", encoding="utf-8")
    assert_usage_error(*cli(capsys, "run", "case2", "--out", tmp_path / "blocker" / "run"), "not a folder")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_an_unwritable_out_is_refused_before_the_run(tmp_path, capsys, no_simulation):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        assert_usage_error(*cli(capsys, "run", "case2", "--out", locked / "run"), "permission denied")
    finally:
        locked.chmod(0o700)


def test_the_default_run_folder_is_inside_runs(tmp_path, capsys):
    os.chdir(tmp_path)
    assert cli(capsys, "run", scenario_file(tmp_path), "--no-plots", "--quiet")[0] == 0
    (folder,) = (tmp_path / "runs").iterdir()
    assert folder.name.startswith("t-") and (folder / "trajectory.csv").is_file()


@pytest.fixture()
def run_folder(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "r"
    path = out.parent / "s.toml"
    path.write_text(BASE, encoding="utf-8")
    assert main(["run", str(path), "--out", str(out), "--no-plots", "--quiet"]) == 0
    return out


@pytest.mark.parametrize("command", ["animate", "view"])
@pytest.mark.parametrize("target,needles", [
    ("folder", ["is a folder"]), ("blocker/x.SUFFIX", ["not a folder"]), ("wrong.png", ["ending in"]),
])
def test_animate_and_view_check_their_output_first(tmp_path, capsys, run_folder, command, target, needles):
    (tmp_path / "folder").mkdir()
    (tmp_path / "blocker").write_text("", encoding="utf-8")
    capsys.readouterr()
    before = files_under(run_folder)
    target = target.replace("SUFFIX", "gif" if command == "animate" else "html")
    assert_usage_error(*cli(capsys, command, run_folder, "--out", tmp_path / target), *needles)
    assert files_under(run_folder) == before


def test_campaign_refuses_a_non_empty_out(tmp_path, capsys):
    out_dir = tmp_path / "c"
    out_dir.mkdir()
    (out_dir / "old.txt").write_text("", encoding="utf-8")
    assert_usage_error(*cli(capsys, "campaign", "--agents", "3", "--trials", "1", "--out", out_dir),
                       "not empty", "--force")
    (tmp_path / "blocker").write_text("", encoding="utf-8")
    assert_usage_error(*cli(capsys, "campaign", "--out", tmp_path / "blocker" / "c"), "not a folder")


def test_prepare_output_dir_empties_only_with_force(tmp_path):
    from swarmpc.outputs import UsageError, prepare_output_dir

    out = tmp_path / "c"
    (out / "failures").mkdir(parents=True)
    (out / "trials.csv").write_text("old", encoding="utf-8")
    with pytest.raises(UsageError, match="not empty"):
        prepare_output_dir(out)
    assert (out / "trials.csv").exists()
    assert prepare_output_dir(out, force=True) == out and list(out.iterdir()) == []
    assert prepare_output_dir(tmp_path / "new") == tmp_path / "new" and not (tmp_path / "new").exists()


def test_campaign_tells_an_invalid_trial_before_writing(tmp_path, capsys):
    out_dir = tmp_path / "c"
    rc, out, err = cli(capsys, "campaign", "--agents", "3", "--trials", "1", "--duration", "12.01", "--out", out_dir)
    assert_usage_error(rc, out, err, "12.01", "not a whole number of steps")
    assert not out_dir.exists()


def test_bench_json_below_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "blocker").write_text("", encoding="utf-8")
    assert_usage_error(*cli(capsys, "bench", "--json", tmp_path / "blocker" / "b.json"), "not a folder")


# -- resources ---------------------------------------------------------------------------
def many_agents(n: int, duration: float) -> str:
    side = int(n**0.5) + 1
    agents = "".join(f"[[agents]]\nstart = [{i % side}.0, {i // side}.0, 0.0]\n" for i in range(n))
    return BASE.split("[[agents]]")[0].replace("duration = 0.1", f"duration = {duration}") + agents


def test_a_run_too_big_for_memory_is_refused_with_the_estimate(tmp_path, capsys, no_simulation):
    out_dir = tmp_path / "out"
    path = scenario_file(tmp_path, many_agents(500, 3600.0))
    assert_usage_error(*cli(capsys, "run", path, "--out", out_dir), "500 agents", "GB", "limit")
    assert not out_dir.exists()
    assert_usage_error(*cli(capsys, "validate", path), "GB")


def test_no_plans_records_less_and_can_fit_a_run_under_the_limit(monkeypatch, capsys, tmp_path):
    from swarmpc import resources
    from swarmpc.resources import estimate

    sc = loads_scenario(many_agents(10, 60.0))
    full, less = estimate(sc), estimate(sc, plans=False)
    assert less.recording_bytes < 0.35 * full.recording_bytes
    monkeypatch.setattr(resources, "memory_limit", lambda: (full.peak_bytes + less.peak_bytes) // 2)
    path = scenario_file(tmp_path, many_agents(10, 60.0))
    assert_usage_error(*cli(capsys, "validate", path), "--no-plans")
    assert cli(capsys, "validate", path, "--no-plans")[0] == 0


def test_the_estimate_matches_what_a_run_records(tmp_path):
    from swarmpc import Simulation
    from swarmpc.resources import estimate

    text = BASE.replace("[[agents]]", "[[obstacles]]\ncenter = [5.0, 5.0, 5.0]\nradius = 1.0\n[[agents]]", 1)
    text += "[[agents]]\nstart = [1.0, 0.0, 0.0]\n[[agents]]\nstart = [0.0, 1.0, 0.0]\n"
    sc = loads_scenario(text)
    for plans in (True, False):
        sim = Simulation(sc, plans=plans)
        res = sim.run()
        arrays = [res.states, res.reference, res.thrust, res.virtual, res.setpoint, res.plans, res.sensed]
        recorded = sum(a.nbytes for a in arrays) + sum(v.nbytes for v in res.solver.__dict__.values())
        if plans:
            recorded += res.plan_pairs.nbytes
        est = estimate(sc, plans=plans).recording_bytes
        assert recorded <= est <= 1.2 * recorded, (plans, recorded, est)
        assert res.plans.shape[2] == (sc.planar_mpc.prediction_horizon + 1 if plans else 3)
        assert (res.plan_pairs is None) == (not plans)


def test_plan_pairs_are_sparse_and_round_trip(tmp_path):
    import numpy as np

    from swarmpc.result import PlanPairs, SimulationResult

    table = np.full((4, 3, 3), -1, dtype=np.int32)
    table[1, 0, 2], table[2, 1, 0], table[3, 2, 1] = 0, 1, 1
    pairs = PlanPairs.from_dense(table)
    assert np.array_equal(pairs.dense(), table) and pairs.neighbours.size == 3
    assert np.array_equal(pairs.truncated(2).dense(), table[:2])
    sc = loads_scenario(BASE + "[[agents]]\nstart = [1.0, 0.0, 0.0]\n")
    from swarmpc import Simulation

    res = Simulation(sc).run()
    res.save(tmp_path / "r")
    again = SimulationResult.load(tmp_path / "r")
    assert np.array_equal(again.plan_steps, res.plan_steps) and (res.plan_steps >= 0).any()
    assert "plan_steps" not in np.load(tmp_path / "r" / "extras.npz").files  # no dense table on disk


def test_the_sparse_table_is_small_when_few_neighbours_are_heard():
    from swarmpc import Simulation

    text = many_agents(16, 0.1) + "[communication]\nrange = 1.5\n"
    res = Simulation(loads_scenario(text)).run()
    dense_bytes = res.plan_steps.nbytes + res.plan_windows.nbytes  # the dense tables of steps and window masks
    assert res.plan_pairs.nbytes < 0.6 * dense_bytes


# -- warnings ----------------------------------------------------------------------------
WARNED = {
    "thrust-below-weight": ("[altitude_mpc]\nthrust_bound = 5.0\nthrust_min = -5.0\n", "below the weight"),
    "failure-after-the-end": ("[[failures]]\nagent = 0\ntime = 20.0\n", "after the run ends"),
    "wind-too-strong": ("[wind]\nmean = [300.0, 0.0, 0.0]\n", "blown away"),
}


@pytest.mark.parametrize("extra,needle", list(WARNED.values()), ids=list(WARNED))
def test_warnings_are_printed_after_the_run_and_stored(tmp_path, capsys, extra, needle):
    path = scenario_file(tmp_path, BASE + extra)
    rc, out, _ = cli(capsys, "run", path, "--out", tmp_path / "out", "--no-plots", "--quiet")
    assert rc == 0
    assert any(line.startswith("warning: ") and needle in line for line in out.splitlines())
    warnings = json.loads((tmp_path / "out" / "metrics.json").read_text())["warnings"]
    assert len(warnings) == 1 and needle in warnings[0]
    assert needle in cli(capsys, "validate", path)[1]


def test_a_plain_run_has_no_warnings(tmp_path, capsys):
    assert cli(capsys, "run", scenario_file(tmp_path), "--out", tmp_path / "out", "--no-plots", "--quiet")[0] == 0
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["warnings"] == []


def test_solver_failures_above_a_few_percent_are_a_warning():
    from types import SimpleNamespace

    import numpy as np

    from swarmpc.checks import run_warnings

    sc = loads_scenario(BASE)
    status = np.zeros((100, 3), dtype=np.int8)
    log = SimpleNamespace(planar_status=status.copy(), altitude_status=status.copy(),
                          altitude_fallback=status.copy())
    log.altitude_status[:50, 0] = 1  # infeasible first attempts solved softly: by design, not a warning
    assert run_warnings(SimpleNamespace(scenario=sc, solver=log)) == []
    log.planar_status[:20, 0] = 2  # 20 of 300: 6.7 %
    (warning,) = run_warnings(SimpleNamespace(scenario=sc, solver=log))
    assert "20 of 300 planar" in warning and "6.7 %" in warning
    log.altitude_fallback[:10, 0] = 2  # held: 10 of 300 = 3.3 %
    assert "10 of 300 altitude" in run_warnings(SimpleNamespace(scenario=sc, solver=log))[1]
