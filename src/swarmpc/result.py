"""What a simulation produced: arrays over steps and agents, written to and read from a run folder.

Compute, then record, then plot: this module does the recording; ``result.plot()`` hands the
result to :mod:`swarmpc.viz`, which is imported only then.

Run folder layout:
    scenario.toml    the scenario as run, every default filled in
    trajectory.csv   one row per agent per control step k = 0..K (columns in TRAJECTORY_COLUMNS)
    metrics.json     figures of merit (see swarmpc.metrics)
    extras.npz       plans, obstacles and per-solve solver records
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .dynamics.state import POS, STATE_NAMES
from .scenario import Scenario, load_scenario, scenario_to_toml

TRAJECTORY_COLUMNS: tuple[str, ...] = (
    ("k", "t", "agent") + STATE_NAMES
    + ("x_ref", "y_ref", "z_ref", "thrust", "ux", "uy", "phi_cmd", "theta_cmd", "psi_cmd")
)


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
    plan_steps: (K+1, N, N) int, [k, i, j] = step of the plan pair agent i's separating planes with
    j used at step k, -1 if none (paper formulation, not heard, too old).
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
    plan_steps: np.ndarray | None = None  # (K+1, N, N) int: step of j's plan that i's planes used, -1 none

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
            **({} if self.plan_steps is None else {"plan_steps": self.plan_steps}), **solver,
        )
        return out

    def _write_csv(self, path: Path) -> None:
        steps, n = self.t.size, self.n_agents
        cols = [
            np.repeat(np.arange(steps), n)[:, None],
            np.repeat(self.t, n)[:, None],
            np.tile(np.arange(n), steps)[:, None],
            self.states.reshape(-1, 12),
            self.reference.reshape(-1, 3),
            self.thrust.reshape(-1, 1),
            self.virtual.reshape(-1, 2),
            self.setpoint.reshape(-1, 3),
        ]
        table = np.hstack(cols)
        # step, t, agent, then 9 significant digits; rows as csv.writer ends them (\r\n). One format
        # per row: ~2.5x faster than a csv.writer row of formatted cells, and the same bytes
        line = "%d,%.4f,%d," + ",".join(["%.9g"] * (table.shape[1] - 3)) + "\r\n"
        with path.open("w", newline="", encoding="utf-8") as fh:
            fh.write(",".join(TRAJECTORY_COLUMNS) + "\r\n")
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
            plan_steps=extras["plan_steps"] if "plan_steps" in extras.files else None,
        )

    # -- drawing -----------------------------------------------------------------------------
    def plot(self, out_dir: str | Path | None = None) -> list:
        """Draw the paper's figures (and more); with out_dir, save PNGs there. Returns the figures."""
        from .viz.figures import plot_result

        return plot_result(self, out_dir)
