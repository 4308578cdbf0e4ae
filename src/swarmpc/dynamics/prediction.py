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


@dataclass(frozen=True)
class CondensedAxis:
    """Condensed forward-Euler double integrator over Hp steps with Hc moves.

    Attributes:
        ts: sampling time Ts, s.
        hp: prediction horizon Hp (steps).
        hc: control horizon Hc (moves).
    Derived (constant) matrices:
        move_to_input: M, (Hp, Hc): U = u_prev + M ΔU.
        sp: (Hp, Hc), d p_h / d ΔU divided by beta.
        sv: (Hp, Hc), d v_h / d ΔU divided by beta.
    """

    ts: float
    hp: int
    hc: int
    move_to_input: np.ndarray = field(init=False, repr=False)
    sp: np.ndarray = field(init=False, repr=False)
    sv: np.ndarray = field(init=False, repr=False)
    _steps: np.ndarray = field(init=False, repr=False)  # (Hp,) h = 1..Hp
    _lp_sum: np.ndarray = field(init=False, repr=False)  # (Hp,) sum_j (h-1-j)
    _gamma_p: np.ndarray = field(init=False, repr=False)  # (Hp,) h(h-1)/2

    def __post_init__(self) -> None:
        hp, hc, ts = self.hp, self.hc, self.ts
        idx = np.arange(hp)
        move = (idx[:, None] >= np.arange(hc)[None, :]).astype(float)  # (Hp, Hc)
        lv = (idx[:, None] >= idx[None, :]).astype(float)  # row h-1: inputs 0..h-1
        lp = np.maximum(idx[:, None] - idx[None, :], 0).astype(float)  # row h-1: (h-1-j)
        steps = idx + 1.0
        object.__setattr__(self, "move_to_input", move)
        object.__setattr__(self, "sv", lv @ move)
        object.__setattr__(self, "sp", ts * (lp @ move))
        object.__setattr__(self, "_steps", steps)
        object.__setattr__(self, "_lp_sum", lp.sum(axis=1))
        object.__setattr__(self, "_gamma_p", steps * (steps - 1.0) / 2.0)

    def free_response(
        self, p0: float, v0: float, u_prev: float, beta: float, gamma: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (Hp,) each at h = 1..Hp with all moves zero."""
        ts = self.ts
        v = v0 + beta * u_prev * self._steps + gamma * self._steps
        p = p0 + ts * v0 * self._steps + ts * beta * u_prev * self._lp_sum + ts * gamma * self._gamma_p
        return p, v

    def inputs(self, u_prev: float, moves: np.ndarray) -> np.ndarray:
        """Applied inputs (Hp,) u(k..k+Hp-1) for moves (Hc,)."""
        return u_prev + self.move_to_input @ moves


def simulate_axis(
    ts: float, p0: float, v0: float, inputs: np.ndarray, beta: float, gamma: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Reference recursion of the model, step by step (for tests): positions, velocities (Hp,)."""
    p, v = p0, v0
    ps, vs = [], []
    for u in inputs:
        p, v = p + ts * v, v + beta * u + gamma
        ps.append(p)
        vs.append(v)
    return np.array(ps), np.array(vs)
