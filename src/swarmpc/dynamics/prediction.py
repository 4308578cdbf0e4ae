"""Prediction models of the LAMPCs, eqs. (7), (14), (15), in condensed form.

Each axis is a forward-Euler double integrator with an adaptive input gain:

    s_{k+1} = A s_k + B_k u_k + G,   A = [[1, Ts], [0, 1]],  B_k = [0, beta_k]^T,  G = [0, gamma]^T

with s = [position, velocity] and

    altitude (7):  u = f_t,  beta_k = -(Ts/m) c_phi_k c_theta_k,  gamma = Ts g
    x, y (14-15):  u = u_x or u_y,  beta_k = -Ts f_t,k / m,  gamma = 0

The inputs over the prediction horizon are parametrised by the moves (10c-10d, 18e-18h):
u(k+i) = u(k-1) + sum_{j<=min(i, Hc-1)} Δu(k+j), i.e. U = u_prev 1 + M ΔU, held after Hc.

Unrolling the recursion (h = 1..Hp):

    v_h = v_0 + beta sum_{i<h} u_i + h gamma
    p_h = p_0 + h Ts v_0 + Ts beta sum_{j<h} (h-1-j) u_j + Ts gamma h(h-1)/2

so P = p_free + beta * Sp ΔU and V = v_free + beta * Sv ΔU with constant Sp, Sv: only the
scalar beta_k changes from step to step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..kernels.prediction import _free_response, axis_plan


@dataclass(frozen=True)
class CondensedAxis:
    """Condensed forward-Euler double integrator over Hp steps with Hc moves.

    Optional input lag (not in the paper; ``lag`` = 0 gives the paper's model exactly): the
    input acting on the axis follows the commanded one through a first-order lag,

        u_act(k+i) = lag * u_act(k+i-1) + (1 - lag) * u_cmd(k+i),   lag = exp(-Ts / tau),

    which models the closed attitude loop between a commanded tilt (12-13) and the tilt reached.
    Then U_act = a u_meas + L_lag U_cmd with a_i = lag^(i+1), L_lag[i, j] = (1-lag) lag^(i-j).

    Attributes:
        ts: sampling time Ts, s.
        hp: prediction horizon Hp (steps).
        hc: control horizon Hc (moves).
        lag: lag factor in [0, 1).
    Derived (constant) matrices:
        move_to_input: M, (Hp, Hc): U_cmd = u_prev + M ΔU.
        sp: (Hp, Hc), d p_h / d ΔU divided by beta.
        sv: (Hp, Hc), d v_h / d ΔU divided by beta.
    """

    ts: float
    hp: int
    hc: int
    lag: float = 0.0
    move_to_input: np.ndarray = field(init=False, repr=False)
    sp: np.ndarray = field(init=False, repr=False)
    sv: np.ndarray = field(init=False, repr=False)
    _steps: np.ndarray = field(init=False, repr=False)  # (Hp,) h = 1..Hp
    _v_prev: np.ndarray = field(init=False, repr=False)  # (Hp,) d v_h / d u_prev, over beta
    _p_prev: np.ndarray = field(init=False, repr=False)  # (Hp,) d p_h / d u_prev, over beta
    _v_meas: np.ndarray = field(init=False, repr=False)  # (Hp,) d v_h / d u_meas, over beta
    _p_meas: np.ndarray = field(init=False, repr=False)  # (Hp,) d p_h / d u_meas, over beta
    _gamma_p: np.ndarray = field(init=False, repr=False)  # (Hp,) h(h-1)/2
    gram_p: np.ndarray = field(init=False, repr=False)  # (Hc, Hc) sp^T sp
    gram_v: np.ndarray = field(init=False, repr=False)  # (Hc, Hc) sv^T sv

    def __post_init__(self) -> None:
        hp, hc, ts, lag = self.hp, self.hc, self.ts, self.lag
        if not 0.0 <= lag < 1.0:
            raise ValueError("lag must lie in [0, 1)")
        idx = np.arange(hp)
        move = (idx[:, None] >= np.arange(hc)[None, :]).astype(float)  # (Hp, Hc)
        lv = (idx[:, None] >= idx[None, :]).astype(float)  # row h-1: inputs 0..h-1
        lp = np.maximum(idx[:, None] - idx[None, :], 0).astype(float)  # row h-1: (h-1-j)
        diff = idx[:, None] - idx[None, :]
        l_lag = np.where(diff >= 0, (1.0 - lag) * lag ** np.maximum(diff, 0), 0.0)  # (Hp, Hp)
        a_meas = lag ** (idx + 1.0)
        steps = idx + 1.0
        object.__setattr__(self, "move_to_input", move)
        object.__setattr__(self, "sv", lv @ l_lag @ move)
        object.__setattr__(self, "sp", ts * (lp @ l_lag @ move))
        object.__setattr__(self, "_steps", steps)
        object.__setattr__(self, "_v_prev", lv @ l_lag.sum(axis=1))
        object.__setattr__(self, "_p_prev", ts * (lp @ l_lag.sum(axis=1)))
        object.__setattr__(self, "_v_meas", lv @ a_meas)
        object.__setattr__(self, "_p_meas", ts * (lp @ a_meas))
        object.__setattr__(self, "_gamma_p", steps * (steps - 1.0) / 2.0)
        object.__setattr__(self, "gram_p", self.sp.T @ self.sp)
        object.__setattr__(self, "gram_v", self.sv.T @ self.sv)

    def free_response(
        self,
        p0: float,
        v0: float,
        u_prev: float,
        beta: float,
        gamma: float = 0.0,
        u_measured: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (Hp,) each at h = 1..Hp with all moves zero.

        u_measured: the input acting now (with a lag; defaults to u_prev).

        One compiled call (:func:`_free_response`) evaluating, element by element and in the
        same order, what the NumPy expressions

            v = v0 + beta (u_prev v_prev + u_meas v_meas) + gamma h
            p = p0 + Ts v0 h + beta (u_prev p_prev + u_meas p_meas) + Ts gamma h(h-1)/2

        evaluate, so the results are the same to the bit (tests/test_mpc_kernels.py)."""
        u_meas = u_prev if u_measured is None else u_measured
        return _free_response(float(p0), float(v0), float(u_prev), float(u_meas), float(beta), float(gamma),
                              *self.response_constants())

    def response_constants(self) -> tuple:
        """The free response's constants, in the order :func:`_free_response` takes them after
        (p0, v0, u_prev, u_meas, beta, gamma): Ts, h, and the (Hp,) sensitivities (for compiled callers)."""
        return (self.ts, self._steps, self._v_prev, self._v_meas, self._p_prev, self._p_meas, self._gamma_p)

    def weighted_gram(self, q_position: float, q_velocity: float) -> np.ndarray:
        """q_position sp^T sp + q_velocity sv^T sv (Hc, Hc), computed once per pair of weights
        (read-only; the cost's Hessian is this times 2 beta_k^2, plus 2 r on the diagonal)."""
        gram = q_position * self.gram_p + q_velocity * self.gram_v
        gram.setflags(write=False)
        return gram

    def inputs(self, u_prev: float, moves: np.ndarray) -> np.ndarray:
        """Commanded inputs (Hp,) u(k..k+Hp-1) for moves (Hc,)."""
        return u_prev + self.move_to_input @ moves


def simulate_axis(
    ts: float, p0: float, v0: float, inputs: np.ndarray, beta: float, gamma: float = 0.0,
    lag: float = 0.0, u_measured: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Reference recursion of the model, step by step (for tests): positions, velocities (Hp,)."""
    p, v, u_act = p0, v0, u_measured
    ps, vs = [], []
    for u in inputs:
        u_act = lag * u_act + (1.0 - lag) * u
        p, v = p + ts * v, v + beta * u_act + gamma
        ps.append(p)
        vs.append(v)
    return np.array(ps), np.array(vs)
