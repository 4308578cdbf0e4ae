"""The rk45 plant: SciPy's RK45 (ode45) reused across the simulator's intervals, the step carried
(:class:`RK45Plant`), and :func:`step_rk45` from scratch. See :mod:`.integrators`."""

from __future__ import annotations

import numpy as np
from scipy.integrate import RK45

from ..kernels.plant import derivative_into, plant_arrays
from .integrators import PlantInputs
from .vehicle import Vehicle

RK45_RTOL = 1e-8
RK45_ATOL = 1e-10
_EMPTY_WIND = np.zeros((0, 3))


class _RestartableRK45(RK45):
    """SciPy's RK45, unchanged, that can start a new initial-value problem without being rebuilt.

    :meth:`restart` sets exactly what ``OdeSolver.__init__`` and ``RungeKutta.__init__`` set for a
    new problem (t, y, t_bound, direction, status, t_old, y_old, h_previous, nfev, f = f(t0, y0),
    h_abs = first_step as ``validate_first_step`` checks it) and keeps what does not depend on it
    (the RHS, rtol/atol, max_step, the stage array K, the error exponent). Stepping is
    SciPy's own ``step``. Built against SciPy 1.17's attributes; ``tests/test_rk45_plant.py``
    checks that a restarted solver equals a new one bit for bit (with rejected steps too). If a
    SciPy version lacks one of these attributes, :class:`RK45Plant` builds a new solver per
    interval instead (public API, ``first_step``; the same numbers, slower).
    """

    STATE = ("t", "y", "t_bound", "direction", "status", "t_old", "y_old", "h_previous", "nfev", "f", "h_abs")

    @classmethod
    def can_restart(cls, solver: RK45) -> bool:
        """Whether ``solver`` has every attribute :meth:`restart` sets (SciPy's private layout)."""
        return all(hasattr(solver, name) for name in cls.STATE)

    def restart(self, y0: np.ndarray, t_bound: float, first_step: float) -> None:
        if not 0.0 < first_step <= t_bound:
            raise ValueError(f"first_step {first_step} not in (0, {t_bound}]")
        self.t = 0.0
        self.y = y0
        self.t_bound = t_bound
        self.direction = np.sign(t_bound)  # t_bound > 0
        self.status = "running"
        self.t_old = None
        self.y_old = None
        self.h_previous = None
        self.nfev = 0
        self.f = self.fun(0.0, y0)
        self.h_abs = first_step


class RK45Plant:
    """SciPy RK45 over consecutive intervals of the plant, inputs held over each (ode45, eqs. 1-3).

    :meth:`step` integrates (N, 12) states over [0, dt] with rtol 1e-8, atol 1e-10, like
    ``solve_ivp(rhs, (0, dt), y, method="RK45")``: the same SciPy code takes the steps; what
    differs is the cost around it, and the first trial step:

    - one SciPy ``RK45`` object is reused (restarted, see :class:`_RestartableRK45`) instead of
      ``solve_ivp`` validating its arguments and building a solver and an ``OdeResult`` per
      interval; its stages call the compiled RHS (eqs. 1-3, :func:`.compiled.derivative_into`)
      directly instead of through ``OdeSolver``'s counting and ``np.asarray`` wrappers;
    - with ``carry_step`` (the default) the first trial step of an interval is the step size
      SciPy proposed after the previous interval's last accepted step (``h_abs``), capped at dt,
      instead of ``select_initial_step``'s estimate (one RHS evaluation and three norms; and on
      1 % (Case 1) to 18 % (Case 2) of the intervals a needlessly small first step, so two steps).
      This is what one continuous ode45 run over many intervals does; the error control is
      SciPy's, unchanged, so a too-large trial step is rejected and shrunk as usual. The first
      interval (and every interval with ``carry_step=False``) uses SciPy's own initial step
      selection, and then the result equals ``solve_ivp``'s bit for bit.

    Measured on 4 ms intervals of Case 1 (3 agents): solve_ivp took 8.07 RHS evaluations per
    interval (1 step on 98.9 %, 2 on the rest) and ~75 µs; here it is 7.00 (one step: f(t0) and
    6 stages) and ~34 µs, nearly all of it SciPy's ``step`` (~25 µs of small NumPy operations,
    6 RHS calls of ~1 µs). One interval agrees with solve_ivp to ~3e-14 (m, rad, m/s, rad/s;
    random states, any carried step); the Case 1/2 Table V figures move by ~2e-10 relative.

    State: the solver and ``h_next`` (s), the carried step; ``intervals`` and ``evaluations``
    count the intervals and RHS evaluations so far.
    """

    def __init__(self, vehicle: Vehicle, *, carry_step: bool = True) -> None:
        self.vehicle = vehicle
        self.carry_step = carry_step
        self.h_next: float | None = None
        self.intervals = 0
        self.evaluations = 0
        self._solver: _RestartableRK45 | None = None
        self._shape: tuple[int, int] | None = None
        self._rhs = None
        self._restartable = False
        self._calls = [0]
        # the inputs held over the current interval: thrust (N,), torque (N, 3), wind, has_wind
        self._held: list = [None, None, _EMPTY_WIND, False]

    def _rhs_for(self, shape: tuple[int, int]):
        """f(t, y) of the stacked (N*12,) state, reading the held inputs (eqs. 1-3, compiled);
        it counts its calls in ``self._calls`` and returns a new float64 (N*12,) array."""
        held, calls = self._held, self._calls
        mass, gravity, inertia, drag = plant_arrays(self.vehicle)

        def rhs(_t: float, y: np.ndarray) -> np.ndarray:
            calls[0] += 1
            out = np.empty(shape)
            derivative_into(y.reshape(shape), held[0], held[1], mass, gravity, inertia, drag, held[2], held[3], out)
            return out.ravel()

        return rhs

    def step(self, states: np.ndarray, inputs: PlantInputs, dt: float) -> np.ndarray:
        """Integrate (N, 12) states over dt (s) with ``inputs`` held; a new (N, 12) array."""
        shape = states.shape
        held = self._held
        held[0] = np.ascontiguousarray(inputs.thrust, dtype=float)
        held[1] = np.ascontiguousarray(inputs.torque, dtype=float)
        if inputs.wind is None:
            held[2], held[3] = _EMPTY_WIND, False
        else:
            held[2], held[3] = np.ascontiguousarray(inputs.wind, dtype=float), True
        y0 = np.array(states, dtype=float).reshape(-1)  # a copy: the solver keeps y0 as its state
        dt = float(dt)
        solver = self._solver
        if shape != self._shape:  # another number of agents: a new problem, nothing carried
            solver = self._solver = None
            self._rhs, self._shape, self.h_next = self._rhs_for(shape), shape, None
        carry = self.carry_step and self.h_next is not None and dt > 0.0
        if carry and solver is not None and self._restartable:
            solver.restart(y0, dt, min(self.h_next, dt))
        else:  # a new solver: SciPy's initial step selection as in solve_ivp, or the carried step
            solver = self._solver = _RestartableRK45(self._rhs, 0.0, y0, dt, rtol=RK45_RTOL, atol=RK45_ATOL,
                                                     first_step=min(self.h_next, dt) if carry else None)
            self._restartable = _RestartableRK45.can_restart(solver)
            # the stages call the RHS directly, not through OdeSolver's wrappers (an nfev counter and
            # np.asarray of what is already a float64 (n,) array): ~2.5 µs of ~37 per interval
            solver.fun = self._rhs
        while solver.status == "running":
            solver.step()
        if solver.status != "finished":  # pragma: no cover - RK45 on a smooth 4 ms interval does not fail
            raise RuntimeError("plant integration failed: RK45 step size too small")
        if solver.t_old is not None and dt > 0.0:  # at least one step was taken
            self.h_next = float(solver.h_abs) if hasattr(solver, "h_abs") else None
        self.intervals += 1
        self.evaluations = self._calls[0]
        return solver.y.reshape(shape)


def step_rk45(states: np.ndarray, inputs: PlantInputs, dt: float, vehicle: Vehicle) -> np.ndarray:
    """Integrate (N, 12) states over dt with SciPy's RK45 (ode45), inputs held, from scratch
    (SciPy's initial step selection): the same numbers as ``solve_ivp(..., method="RK45")``."""
    return RK45Plant(vehicle, carry_step=False).step(states, inputs, dt)
