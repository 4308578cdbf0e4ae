"""``swarmpc bench --quick``: the report is complete and every figure is a positive number.

No timing is asserted (the machine may be busy); only that each part ran and reported.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from swarmpc.bench import grid_scenario
from swarmpc.cli import main


def _positive(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0


def _stats_ok(entry: dict) -> bool:
    return all(_positive(entry[key]) for key in ("median", "p99"))


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "bench.json"
    assert main(["bench", "--quick", "--json", str(out)]) == 0
    return json.loads(out.read_text())


def test_case1_end_to_end(report):
    c1 = report["case1"]
    assert c1["agents"] == 3 and c1["steps_full"] == 1885 and c1["extrapolated"]
    for key in ("rk45", "rk4", "rk45_2_workers", "rk4_2_workers", "paper_method"):
        assert _positive(c1[key]["wall_s"]) and _positive(c1[key]["real_time_factor"]), key
        assert _stats_ok(c1[key]["step_ms"]), key
    assert "extrapolated" in c1["paper_method"]["note"]
    assert _stats_ok(c1["paper_method"]["paired_default_step_ms"])
    for key in ("rk45_over_rk4", "rk45_1_over_2_workers", "rk4_1_over_2_workers", "paper_method_over_default",
                "paper_method_over_default_paired_steps"):
        assert _positive(c1["ratios"][key]), key
    assert c1["rk4_vs_rk45_max_relative_difference"] < 0.02


def test_controller_split(report):
    split = report["controller"]["rk45"]
    for part in ("controller_total", "qp_assembly", "solve", "pid", "messaging"):
        assert _stats_ok(split[part]), part
    for part in ("avoidance_rows", "solve_in_daqp", "daqp_setup_planar", "plant"):
        assert _stats_ok(split["of_which"][part]), part
    fused = report["controller"]["rk4"]
    assert _stats_ok(fused["of_which"]["inner_loop"]) and "pid" not in fused
    for s in (split, fused):  # the x-y QP's set-up is a part of DAQP's time (its own timers, both)
        assert 0 < s["of_which"]["daqp_setup_planar"]["mean"] < s["of_which"]["solve_in_daqp"]["mean"]


def test_plant_and_scaling(report):
    plant = report["plant"]["N=3"]
    for key in ("legacy_python_numpy_rk4", "rk45_solve_ivp", "rk45_carried", "rk4_compiled"):
        assert _positive(plant[key]), key
    scaling = report["scaling"]
    assert "grid" in scaling["scenario"] and _positive(scaling["communication_range_m"])
    for n in (3, 10):
        row = scaling[f"N={n}"]
        assert row["agents"] == n
        assert _stats_ok(row["step_ms"]) and _positive(row["real_time_factor"])
        assert _positive(row["peak_traced_memory_mb"]) and _positive(row["per_agent_step_us"])
        assert _stats_ok(row["controller"]["controller_total"])
        assert _stats_ok(row["two_workers"]["step_ms"]) and _positive(row["two_workers"]["speedup"])
    for key in ("cpu", "cores", "numba", "load_average_at_start", "load_average_at_end"):
        assert key in report["machine"]
    assert _positive(report["bench_wall_s"]) and _positive(report["peak_rss_mb"])


def test_process_startup(report):
    s = report["startup"]
    assert "first 40 steps" in s["scenario"] and s["repeats"] == 1
    phases = ("import_s", "construct_s", "first_step_s", "other_steps_s", "result_s")
    for key in ("interpreter_s", "process_s", "cli_run_s", "startup_s") + phases:
        assert _positive(s[key]), key
    # the phases are timed inside the child process, process_s around it from outside
    assert sum(s[key] for key in phases) < s["process_s"]
    assert s["startup_s"] == pytest.approx(s["process_s"] - s["other_steps_s"] - s["result_s"])
    assert s["import_s"] > s["interpreter_s"]  # NumPy, SciPy, numba, pydantic: more than a bare interpreter


def test_grid_scenario():
    sc = grid_scenario(10, 5, comm_range=3.0)
    starts = np.array([a.start for a in sc.agents])
    assert len(starts) == 10 and sc.steps == 5 and sc.reference.type == "line"
    assert sc.communication.range == 3.0
    gaps = np.linalg.norm(starts[:, None] - starts[None], axis=2) + np.eye(10) * 99
    assert gaps.min() == pytest.approx(1.0)  # a 1 m grid


def test_bench_rejects_a_folder_as_json(tmp_path, capsys):
    assert main(["bench", "--quick", "--json", str(tmp_path)]) == 2
    assert "expected a file path" in capsys.readouterr().err


def test_a_timed_call_inside_another_does_not_add_its_wrappers_cost():
    """The probe's wrappers nest (a solve inside ``update``): the outer time is net of the inner
    wrapper's bookkeeping, here made slow on purpose (5 ms against calls of well under 1 ms)."""
    import time

    from swarmpc.bench.probe import _Overhead, _timed_with

    overhead, seen = _Overhead(), {}
    inner = _timed_with(lambda: None, lambda dt, _a: time.sleep(0.005) or seen.setdefault("inner", dt),
                        overhead=overhead)
    outer = _timed_with(lambda: [inner() for _ in range(3)], lambda dt, _a: seen.setdefault("outer", dt),
                        overhead=overhead)
    t0 = time.perf_counter()
    outer()
    wall = time.perf_counter() - t0
    assert wall > 0.015 and 0 < seen["outer"] < 0.002 and overhead.spent > 0.015




def test_network_part_reports_lockstep_overhead_and_misses():
    """``swarmpc bench --network``'s part: one world and three agent processes over Zenoh on
    loopback, lock-step against the same swarm in one process, and the same in real time."""
    pytest.importorskip("zenoh")
    from swarmpc.bench.network import bench_network, format_network

    rep = bench_network(lockstep_ns=(3,), realtime_ns=(3,), steps=20, log=lambda _msg: None)
    (lock,), (rt,) = rep["lockstep"], rep["realtime"]
    assert lock["n"] == 3 and _positive(lock["in_process_step_ms"]) and _positive(lock["zenoh_step_ms"])
    assert rt["n"] == 3 and len(rt["misses_per_agent"]) == 3 and 0 <= rt["miss_rate"] <= 1
    assert "over Zenoh" in format_network(rep)
