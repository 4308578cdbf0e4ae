"""The command line's memory guard (a run too big for the machine is refused with the estimate,
before any work), the sparse plan table it counts on, and the warnings printed after a run."""

from __future__ import annotations

import json

import pytest

from swarmpc.scenario import loads_scenario
from cli_helpers import BASE, assert_usage_error, cli, no_simulation, scenario_file  # noqa: F401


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


def test_the_estimate_counts_the_plan_windows_the_controllers_make():
    from swarmpc import Simulation
    from swarmpc.coordination.window import DEPTH, ROWS_STEP
    from swarmpc.resources import WINDOW_ROWS_STEP, WINDOW_SLOTS, estimate

    assert (WINDOW_SLOTS, WINDOW_ROWS_STEP) == (DEPTH, ROWS_STEP)
    sc = loads_scenario(many_agents(12, 0.1))
    sim = Simulation(sc)
    sim.run()
    held = sum(a.history.window.arrays.plans.nbytes for a in sim.agents)
    assert held <= estimate(sc).controller_bytes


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
