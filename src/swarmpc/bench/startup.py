"""Part 5: what a new process pays before and around a run, as a user running ``swarmpc run`` in
a shell loop pays it every time.

Each repeat starts fresh interpreters (``sys.executable``, the same environment and numba cache):

- ``interpreter_s``: ``python -c pass``, the interpreter alone (wall time from this process);
- a script that times, with ``time.perf_counter``, importing swarmpc's command line and
  simulator (NumPy, numba, pydantic, the package's modules; SciPy's integrators only come with
  the RK45 plant), configuring Case 1 with the RK4 plant (``Simulation``: numba loads the kernels
  it calls from its cache at their first call), the first step (the agent step's kernels), the
  other steps and ``result()``; and ``process_s``, that script's whole wall time from this process;
- ``cli_run_s``: ``swarmpc run case1 --integrator rk4 --no-plots --quiet`` into a temporary
  folder (outputs written: trajectory.csv, metrics.json, extras.npz, scenario.toml);
- ``startup_s``: ``process_s`` less the steps after the first and ``result()``: what the process
  pays that is not the run at speed (interpreter, imports, kernels, the first step, exit);
- ``exit_and_rest_s``: ``process_s`` less ``interpreter_s`` and the timed phases: mostly the
  interpreter's exit, which finalises the imported modules (numba's, SciPy's).

Medians over the repeats. With ``steps`` set, Case 1 is cut to that many steps (a TOML file of the
cut scenario for the CLI run).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from ..scenario import load_scenario, scenario_to_toml
from .probe import perf
from .scenarios import truncated

PHASES = ("import_s", "construct_s", "first_step_s", "other_steps_s", "result_s")

_SCRIPT = """
import json, sys, time
t0 = time.perf_counter()
import swarmpc.cli, swarmpc.simulation
import swarmpc
from swarmpc.scenario import load_scenario
t1 = time.perf_counter()
sim = swarmpc.Simulation(load_scenario(sys.argv[1]), integrator="rk4")
t2 = time.perf_counter()
sim.step()
t3 = time.perf_counter()
while not sim.done:
    sim.step()
t4 = time.perf_counter()
sim.fleet.close()
sim.result()
t5 = time.perf_counter()
print(json.dumps(dict(zip({phases!r}, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)))))
""".format(phases=PHASES)

_CLI = "import sys; from swarmpc.cli import main; sys.exit(main(sys.argv[1:]))"


def _timed(args: list[str]) -> tuple[float, str]:
    """Wall time of a child process (``sys.executable`` ``args``) and its standard output."""
    t0 = perf()
    done = subprocess.run([sys.executable, *args], capture_output=True, text=True)
    wall = perf() - t0
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RuntimeError(f"start-up benchmark: a child process exited with {done.returncode}: {last}")
    return wall, done.stdout


def bench_startup(repeats: int, steps: int | None = None) -> dict:
    """Part 5 (module docstring): medians over ``repeats`` fresh processes."""
    with tempfile.TemporaryDirectory(prefix="swarmpc-bench-") as tmp:
        scenario = "case1"
        if steps is not None:
            scenario = str(Path(tmp) / "case1_cut.toml")
            Path(scenario).write_text(scenario_to_toml(truncated(load_scenario("case1"), steps)), encoding="utf-8")
        rows: dict[str, list[float]] = {key: [] for key in ("interpreter_s", "process_s", "cli_run_s", *PHASES)}
        for r in range(repeats):
            rows["interpreter_s"].append(_timed(["-c", "pass"])[0])
            wall, out = _timed(["-c", _SCRIPT, scenario])
            rows["process_s"].append(wall)
            for key, value in json.loads(out.strip().splitlines()[-1]).items():
                rows[key].append(value)
            cli = ["-c", _CLI, "run", scenario, "--integrator", "rk4", "--no-plots", "--quiet",
                   "--out", str(Path(tmp) / f"run{r}")]
            rows["cli_run_s"].append(_timed(cli)[0])
    n = len(rows["process_s"])  # per repeat, then medians: the derived times of the same processes
    rows["startup_s"] = [rows["process_s"][r] - rows["other_steps_s"][r] - rows["result_s"][r] for r in range(n)]
    rows["exit_and_rest_s"] = [rows["process_s"][r] - rows["interpreter_s"][r] - sum(rows[k][r] for k in PHASES)
                               for r in range(n)]
    return {
        "scenario": "case1, rk4 plant" + ("" if steps is None else f", first {steps} steps"),
        "repeats": repeats,
        "definition": "fresh interpreters; medians; the phases are timed inside the script, "
                      "process_s and cli_run_s from outside",
        **{key: float(np.median(values)) for key, values in rows.items()},
    }


def format_startup(s: dict) -> list[str]:
    """The part's lines in the text report."""
    return [
        f"\nProcess start-up ({s['scenario']}; median of {s['repeats']} fresh processes):",
        f"  interpreter alone {s['interpreter_s']:.2f} s; import swarmpc {s['import_s']:.2f} s; "
        f"configure (kernels loaded from the cache) {s['construct_s']:.2f} s; first step {s['first_step_s']:.3f} s",
        f"  the other steps {s['other_steps_s']:.2f} s, result() {s['result_s']:.3f} s; the process "
        f"{s['process_s']:.2f} s, of which {s['startup_s']:.2f} s not the steps at speed (interpreter, imports, "
        f"kernels, first step, exit; the exit and the rest {s['exit_and_rest_s']:.2f} s)",
        f"  swarmpc run (--integrator rk4 --no-plots, outputs written) {s['cli_run_s']:.2f} s",
    ]
