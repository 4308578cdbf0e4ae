"""``swarmpc bench``: how fast the simulator and the controllers are on the machine it runs on.

Five parts, one after the other (never in parallel, so that the runs do not compete for the
cores); all but the last in this process:

1. **Case 1 end to end** (3 agents, 1885 steps): wall time of construct + step to the end +
   metrics, with the RK45 plant (the faithful default) and the compiled RK4 plant, with one and
   two worker processes, repeated and interleaved, medians reported; and **the paper's method as
   published** (``--preset paper --solver slsqp``: the keep-out rows with true distances, SciPy's
   SLSQP for fmincon's SQP, the RK45 plant for ode45) against the default (DAQP, RK4), stepped in
   windows of 50 steps each followed by the same steps of the default, so the ratio over the same
   steps (``paper_method_over_default_paired_steps``) does not depend on which phase of a shared
   machine each met.
2. **Controller time per agent-step** (median, p99), split into QP assembly (everything in the
   agent's MPC update that is not the solver, of which: avoidance rows), solve (the solver call,
   of which: inside DAQP's C code, by its own timers), PID and messaging. Measured by wrapping the controllers'
   methods and the simulator's inner-loop functions with ``time.perf_counter`` from the outside;
   no timing code lives in the controllers.
3. **Plant kernels**: one control interval's inner loop (5 PID updates + 5 plant steps for every
   agent) as it was (a Python call per agent, NumPy RK4), with RK45 today, and compiled RK4.
4. **Scaling**: N = 3, 10, 30, 100 agents on one generated scenario (:func:`grid_scenario`),
   neighbours pruned by a communication range (the project's ``LinkModelTransport`` with
   ``[communication] range``), RK4 plant: median and p99
   swarm step, controller split, peak traced memory, real-time factor.
5. **Process start-up** (:mod:`.startup`): fresh interpreters, as a shell loop of ``swarmpc run``
   starts them: the interpreter, importing swarmpc, configuring Case 1 (numba loads the kernels
   from its cache), the first step, the rest; and ``swarmpc run`` itself.

Nothing here asserts a time; the tests only check that the report is complete and positive.

Modules: :mod:`.scenarios` (grid swarm, truncation), :mod:`.probe` (timing wrappers, controller
split), :mod:`.case1` (parts 1-2), :mod:`.kernels` (parts 3-4), :mod:`.startup` (part 5),
:mod:`.report` (machine, text),
:mod:`.harness` (configuration, :func:`run_bench`).
"""

from __future__ import annotations

from ..control.qp import blas_threads
from .case1 import RunTiming, bench_case1, bench_controller, timed_run
from .harness import BenchConfig, run_bench, warm_up
from .kernels import bench_plant, bench_scaling
from .probe import CONTROLLER_PARTS, DETAIL_PARTS, Probe, controller_split, instrumented, profile_run
from .report import format_report, machine_info
from .scenarios import grid_scenario, truncated

__all__ = [
    "BenchConfig", "CONTROLLER_PARTS", "DETAIL_PARTS", "Probe", "RunTiming", "bench_case1", "bench_controller",
    "bench_plant", "bench_scaling", "blas_threads", "controller_split", "format_report", "grid_scenario",
    "instrumented", "machine_info", "profile_run", "run_bench", "timed_run", "truncated", "warm_up",
]
