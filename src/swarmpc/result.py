"""What a simulation produced: arrays over steps and agents, written to and read from a run folder.

Compute, then record, then plot: this module does the recording; ``result.plot()`` hands the
result to :mod:`swarmpc.viz`, which is imported only then.

Run folder layout:
    scenario.toml    the scenario as run, every default filled in
    trajectory.csv   one row per agent per control step k = 0..K (columns in TRAJECTORY_COLUMNS)
    metrics.json     figures of merit (see swarmpc.metrics)
    extras.npz       plans, obstacles, plan pairs (sparse) and per-solve solver records
"""

from __future__ import annotations

import json
from array import array
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .coordination.messages import PairsUsed
from .dynamics.state import POS, STATE_NAMES
from .scenario import Scenario, load_scenario, scenario_to_toml

TRAJECTORY_COLUMNS: tuple[str, ...] = (
    ("k", "t", "agent") + STATE_NAMES
    + ("x_ref", "y_ref", "z_ref", "thrust", "ux", "uy", "phi_cmd", "theta_cmd", "psi_cmd")
)


class PlanPairs:
    """Which plan pair each agent's separating planes used, per step, stored sparsely.

    Dense, it would be a (K+1, N, N) table ([k, i, j] = step s of the plan pair agent i's planes
    with j used at step k, -1 if none), which grows with N^2; here only the pairs that exist are
    kept: per (k, i) how many (``counts``, int16), then the neighbours j (int16) and the plan
    steps s (int32) of every row k * N + i in turn (``offsets`` = the counts' running sum). Rows
    are added step by step with :meth:`add`, into compact ``array`` buffers (as fast as the dense
    table's item writes; 2 bytes per agent-step and 6 per pair). With the plan window every pair
    also has a bit mask of the plan pairs used (``windows``, uint16: bit d for the pair of step
    s - d, bit 0 the newest; ``coordination.avoidance.PairsUsed``; 1 where only the newest was).
    """

    def __init__(self, steps: int, n: int) -> None:
        self.steps, self.n = steps, n
        self._counts = array("h")
        self._j = array("h")
        self._s = array("i")
        self._w = array("H")

    def add(self, k: int, pairs_per_agent: list[dict[int, int]]) -> None:
        """Step k's {neighbour: plan step} of agents 0..N-1 (steps in order, each once)."""
        js, ss, ws, counts = self._j, self._s, self._w, self._counts
        if self.n <= 16:  # per agent: fewer temporaries
            for pairs in pairs_per_agent:
                if pairs:
                    js.extend(pairs)
                    ss.extend(pairs.values())
                    window = getattr(pairs, "window", None)
                    ws.extend([window.get(j, 1) for j in pairs] if window else [1] * len(pairs))
                counts.append(len(pairs))
        else:  # per step: one list per buffer
            js.fromlist([j for pairs in pairs_per_agent for j in pairs])
            ss.fromlist([s for pairs in pairs_per_agent for s in pairs.values()])
            ws.fromlist([_window(pairs, j) for pairs in pairs_per_agent for j in pairs])
            counts.fromlist(list(map(len, pairs_per_agent)))

    @property
    def counts(self) -> np.ndarray:
        return np.frombuffer(self._counts, dtype=np.int16).copy() if self._counts else np.zeros(0, dtype=np.int16)

    @property
    def offsets(self) -> np.ndarray:
        """Row r's pairs are entries offsets[r]:offsets[r + 1]."""
        return np.concatenate([[0], np.cumsum(self.counts, dtype=np.int64)])

    @property
    def neighbours(self) -> np.ndarray:
        return np.frombuffer(self._j, dtype=np.int16).copy() if self._j else np.zeros(0, dtype=np.int16)

    @property
    def plan_steps(self) -> np.ndarray:
        return np.frombuffer(self._s, dtype=np.int32).copy() if self._s else np.zeros(0, dtype=np.int32)

    @property
    def windows(self) -> np.ndarray:
        return np.frombuffer(self._w, dtype=np.uint16).copy() if self._w else np.zeros(0, dtype=np.uint16)

    @property
    def nbytes(self) -> int:
        return 2 * len(self._counts) + 2 * len(self._j) + 4 * len(self._s) + 2 * len(self._w)

    def truncated(self, steps: int) -> "PlanPairs":
        """The first ``steps`` steps."""
        rows = steps * self.n
        count = int(self.offsets[rows])
        return PlanPairs._of(steps, self.n, self._counts[:rows], self._j[:count], self._s[:count], self._w[:count])

    @staticmethod
    def _of(steps: int, n: int, counts, js, ss, ws=None) -> "PlanPairs":
        out = PlanPairs(steps, n)
        out._counts, out._j, out._s = array("h", counts), array("h", js), array("i", ss)
        out._w = array("H", ws if ws is not None else [1] * len(out._s))
        return out

    def dense(self) -> np.ndarray:
        """The (K+1, N, N) int32 table (-1: no plane)."""
        steps, n = self.steps, self.n
        table = np.full((steps, n, n), -1, dtype=np.int32)
        counts = self.counts[: steps * n]
        rows = np.repeat(np.arange(counts.size), counts)
        k, i = np.divmod(rows, n)
        table[k, i, self.neighbours[: rows.size].astype(np.intp)] = self.plan_steps[: rows.size]
        return table

    def dense_windows(self) -> np.ndarray:
        """The (K+1, N, N) uint16 table of the pairs' window masks (0: no plane)."""
        steps, n = self.steps, self.n
        table = np.zeros((steps, n, n), dtype=np.uint16)
        counts = self.counts[: steps * n]
        rows = np.repeat(np.arange(counts.size), counts)
        k, i = np.divmod(rows, n)
        table[k, i, self.neighbours[: rows.size].astype(np.intp)] = self.windows[: rows.size]
        return table

    @staticmethod
    def from_dense(table: np.ndarray, windows: np.ndarray | None = None) -> "PlanPairs":
        """From the dense tables of :meth:`dense` and (optionally) :meth:`dense_windows`."""
        steps, n, _ = table.shape
        out = PlanPairs(steps, n)
        for k in range(steps):
            rows = []
            for i in range(n):
                row = PairsUsed()
                rows.append(row)
                for j in np.flatnonzero(table[k, i] >= 0):
                    row[int(j)] = int(table[k, i, j])
                    row.window[int(j)] = 1 if windows is None else int(windows[k, i, j])
            out.add(k, rows)
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """For extras.npz."""
        return {"plan_pairs_counts": self.counts, "plan_pairs_neighbours": self.neighbours,
                "plan_pairs_steps": self.plan_steps, "plan_pairs_windows": self.windows,
                "plan_pairs_shape": np.array([self.steps, self.n])}

    @staticmethod
    def from_arrays(extras) -> "PlanPairs":
        steps, n = (int(v) for v in extras["plan_pairs_shape"])
        return PlanPairs._of(steps, n, extras["plan_pairs_counts"].astype(np.int16).tolist(),
                             extras["plan_pairs_neighbours"].astype(np.int16).tolist(),
                             extras["plan_pairs_steps"].astype(np.int32).tolist(),
                             extras["plan_pairs_windows"].astype(np.uint16).tolist()
                             if "plan_pairs_windows" in extras.files else None)


@dataclass(frozen=True)
class SolverLog:
    """Per-solve records, arrays of shape (K+1, N) (one solve of each MPC per agent and step).

    *_status: 0 optimal, 1 infeasible, 2 failed (first attempt). *_fallback: 0 none, 1 soft, 2 hold.
    *_time: wall time of the solver calls, s. planar_slack: keep-out slack used, m;
    planar_near_slack: slack on the rows of the first prediction steps, m.
    """

    altitude_status: np.ndarray
    altitude_fallback: np.ndarray
    altitude_time: np.ndarray
    planar_status: np.ndarray
    planar_fallback: np.ndarray
    planar_time: np.ndarray
    planar_slack: np.ndarray
    planar_near_slack: np.ndarray
    agent_rows: np.ndarray
    obstacle_rows: np.ndarray

    @staticmethod
    def allocate(steps: int, n: int) -> "SolverLog":
        return SolverLog(
            *(np.zeros((steps, n), dtype=np.int8) for _ in range(2)),
            np.zeros((steps, n)),
            *(np.zeros((steps, n), dtype=np.int8) for _ in range(2)),
            np.zeros((steps, n)),
            np.zeros((steps, n)),
            np.zeros((steps, n)),
            np.zeros((steps, n), dtype=np.int32),
            np.zeros((steps, n), dtype=np.int32),
        )


@dataclass(frozen=True)
class SimulationResult:
    """Everything recorded at control steps k = 0..K for N agents and M obstacles.

    t: (K+1,) s. states: (K+1, N, 12). reference: (K+1, N, 3) m. thrust: (K+1, N) N.
    virtual: (K+1, N, 2) [u_x, u_y]. setpoint: (K+1, N, 3) [phi_d, theta_d, psi_d] rad.
    plans: (K+1, N, Hp+1, 3) m, each agent's plan made at step k (row 0 = its position).
    plan_pairs: :class:`PlanPairs` (sparse); ``plan_steps`` is its dense (K+1, N, N) int table,
    [k, i, j] = step of the plan pair agent i's separating planes with j used at step k, -1 if none
    (paper formulation, not heard, too old). None when not recorded (``--no-plans``).
    obstacle_centers: (K+1, M, 3) m. obstacle_radii: (M,) m. sensed: (K+1, N, M) bool.
    """

    scenario: Scenario
    t: np.ndarray
    states: np.ndarray
    reference: np.ndarray
    thrust: np.ndarray
    virtual: np.ndarray
    setpoint: np.ndarray
    plans: np.ndarray
    obstacle_centers: np.ndarray
    obstacle_radii: np.ndarray
    sensed: np.ndarray
    solver: SolverLog
    wall_time_s: float = float("nan")
    metrics: dict = field(default_factory=dict)
    plan_pairs: PlanPairs | None = None  # which plan pair each agent's planes used (sparse)

    @property
    def plan_steps(self) -> np.ndarray | None:
        """(K+1, N, N) int32: step of j's plan that i's planes used at step k, -1 none (made on demand)."""
        return None if self.plan_pairs is None else self.plan_pairs.dense()

    @property
    def plan_windows(self) -> np.ndarray | None:
        """(K+1, N, N) uint16: the plan pairs i's planes with j used at step k, bit d for the pair
        of step plan_steps[k, i, j] - d (0: none; made on demand)."""
        return None if self.plan_pairs is None else self.plan_pairs.dense_windows()

    @property
    def n_agents(self) -> int:
        return self.states.shape[1]

    @property
    def positions(self) -> np.ndarray:
        """(K+1, N, 3) m."""
        return self.states[:, :, POS]

    # -- writing ---------------------------------------------------------------------------
    def save(self, out_dir: str | Path) -> Path:
        """Write the run folder; returns its path."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "scenario.toml").write_text(scenario_to_toml(self.scenario), encoding="utf-8")
        self._write_csv(out / "trajectory.csv")
        (out / "metrics.json").write_text(json.dumps(self.metrics, indent=2) + "\n", encoding="utf-8")
        solver = {f"solver_{k}": v for k, v in self.solver.__dict__.items()}
        np.savez(  # not compressed: 1.5x the size (float plans barely compress) in 1/20 of the time
            out / "extras.npz", plans=self.plans.astype(np.float32), obstacle_centers=self.obstacle_centers,
            obstacle_radii=self.obstacle_radii, sensed=self.sensed, wall_time_s=self.wall_time_s,
            **({} if self.plan_pairs is None else self.plan_pairs.arrays()), **solver,
        )
        return out

    def _write_csv(self, path: Path) -> None:
        steps, n = self.t.size, self.n_agents
        # step, t, agent, then 9 significant digits; rows as csv.writer ends them (\r\n). One format
        # per row: ~2.5x faster than a csv.writer row of formatted cells, and the same bytes.
        # Written in blocks of steps, so that the text never needs more than a few MB at once
        line = "%d,%.4f,%d," + ",".join(["%.9g"] * (len(TRAJECTORY_COLUMNS) - 3)) + "\r\n"
        block = max(1, 20000 // n)
        with path.open("w", newline="", encoding="utf-8") as fh:
            fh.write(",".join(TRAJECTORY_COLUMNS) + "\r\n")
            for start in range(0, steps, block):
                ks = slice(start, min(steps, start + block))
                rows = self.t[ks].size
                table = np.hstack([
                    np.repeat(np.arange(start, start + rows), n)[:, None],
                    np.repeat(self.t[ks], n)[:, None],
                    np.tile(np.arange(n), rows)[:, None],
                    self.states[ks].reshape(-1, 12),
                    self.reference[ks].reshape(-1, 3),
                    self.thrust[ks].reshape(-1, 1),
                    self.virtual[ks].reshape(-1, 2),
                    self.setpoint[ks].reshape(-1, 3),
                ])
                fh.write("".join([line % row for row in map(tuple, table.tolist())]))

    # -- reading ---------------------------------------------------------------------------
    @staticmethod
    def load(run_dir: str | Path) -> "SimulationResult":
        """Read a run folder written by :meth:`save`."""
        run = Path(run_dir)
        scenario = load_scenario(run / "scenario.toml")
        data = np.loadtxt(run / "trajectory.csv", delimiter=",", skiprows=1)
        data = np.atleast_2d(data)
        n = int(data[:, 2].max()) + 1
        steps = data.shape[0] // n
        table = data.reshape(steps, n, -1)
        col = {name: i for i, name in enumerate(TRAJECTORY_COLUMNS)}
        extras = np.load(run / "extras.npz")
        metrics_path = run / "metrics.json"
        metrics = json.loads(metrics_path.read_text()) if metrics_path.exists() else {}
        stored = {k[len("solver_"):]: extras[k] for k in extras.files if k.startswith("solver_")}
        shape = stored["planar_slack"].shape
        # run folders written before a record was added get it as zeros
        solver = SolverLog(**{f: stored.get(f, np.zeros(shape)) for f in SolverLog.__dataclass_fields__})
        return SimulationResult(
            scenario=scenario,
            t=table[:, 0, col["t"]],
            states=table[:, :, col["x"] : col["r"] + 1],
            reference=table[:, :, col["x_ref"] : col["z_ref"] + 1],
            thrust=table[:, :, col["thrust"]],
            virtual=table[:, :, col["ux"] : col["uy"] + 1],
            setpoint=table[:, :, col["phi_cmd"] : col["psi_cmd"] + 1],
            plans=extras["plans"].astype(float),
            obstacle_centers=extras["obstacle_centers"],
            obstacle_radii=extras["obstacle_radii"],
            sensed=extras["sensed"],
            solver=solver,
            wall_time_s=float(extras["wall_time_s"]),
            metrics=metrics,
            plan_pairs=_plan_pairs(extras),
        )

    # -- drawing -----------------------------------------------------------------------------
    def plot(self, out_dir: str | Path | None = None) -> list:
        """Draw the paper's figures (and more); with out_dir, save PNGs there. Returns the figures."""
        from .viz.figures import plot_result

        return plot_result(self, out_dir)


def _window(pairs: dict[int, int], j: int) -> int:
    window = getattr(pairs, "window", None)
    return window.get(j, 1) if window else 1


def _plan_pairs(extras) -> PlanPairs | None:
    if "plan_pairs_counts" in extras.files:
        return PlanPairs.from_arrays(extras)
    if "plan_steps" in extras.files:  # a dense table
        return PlanPairs.from_dense(extras["plan_steps"])
    return None
