"""Wind on the plant: a steady mean plus Dryden turbulence (MIL-F-8785C, low altitude).

The controllers never see the wind; the simulator passes ``WindField.sample(...)`` as the
``wind`` argument of the plant (``rigid_body.swarm_derivative``), where it acts through the
linear drag force ``drag * (wind - v_I)``.

Model (MIL-F-8785C, low altitude, h < 1000 ft; h in ft inside the formulas):

- intensities: sigma_w = 0.1 W20 with W20 = 15 / 30 / 45 kn (light / moderate / severe), and
  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4;
- scale lengths: L_w = h, L_u = L_v = h / (0.177 + 0.000823 h)^1.2;
- spectra (Taylor's frozen turbulence at airspeed V, T = L / V):
  H_u(s) ~ 1 / (1 + T_u s),  H_v,w(s) ~ (1 + sqrt(3) T s) / (1 + T s)^2,
  i.e. autocorrelations R_u(tau) = sigma_u^2 exp(-tau/T_u) and
  R_v,w(tau) = sigma^2 (1 - tau / (2 T)) exp(-tau/T).

The gust components are aligned with the horizontal mean wind: u along it, v across it
(horizontal, to its right), w down (inertial x, y, z when the horizontal mean is zero).
Altitude is h = -z (NED, the ground at z = 0), clamped to [10 ft, 1000 ft] (the model is not
defined at the ground). The airspeed V = |mean - v_I| of each agent is floored at
:data:`MIN_AIRSPEED` so that a hovering agent in calm air still sees turbulence that evolves.

Discretisation: each filter runs in time normalised by its T, where its state has a fixed
stationary covariance (unit for u; I/4 for the critically damped pair of v and w, whose output
xi + sqrt(3) dxi/ds has unit variance). The step is the exact transition over dt / T and the
noise covariance is P - Phi P Phi^T, so the output is exactly stationary with variance sigma^2
even when V and h (hence T and sigma) change from step to step. States start in the stationary
distribution (no warm-up transient). Every agent has its own filters; the white noise is drawn
from ``numpy.random.default_rng(seed)``, so a seed gives the same gusts.
"""

from __future__ import annotations

import numpy as np

from ..scenario.schema import Turbulence, WindConfig

FT = 0.3048  # m per ft
KNOT = 1852.0 / 3600.0  # m/s per knot
W20_KNOTS = {Turbulence.LIGHT: 15.0, Turbulence.MODERATE: 30.0, Turbulence.SEVERE: 45.0}
MIN_ALTITUDE = 10.0 * FT  # m, below this the intensities and scale lengths of 10 ft are used
MAX_ALTITUDE = 1000.0 * FT  # m, the low-altitude model's upper end
MIN_AIRSPEED = 1.0  # m/s, floor on V in T = L / V

_SQRT3 = float(np.sqrt(3.0))


def _altitude_ft(altitude_m) -> np.ndarray:
    return np.clip(np.asarray(altitude_m, dtype=float), MIN_ALTITUDE, MAX_ALTITUDE) / FT


def dryden_sigmas(altitude_m, turbulence: Turbulence | str) -> np.ndarray:
    """RMS gust velocities (sigma_u, sigma_v, sigma_w), m/s, at altitude h (m, above ground).

    ``altitude_m`` of shape (...) gives (..., 3); zeros for "none".
    """
    turbulence = Turbulence(turbulence)
    h = _altitude_ft(altitude_m)
    if turbulence is Turbulence.NONE:
        return np.zeros(h.shape + (3,))
    sigma_w = 0.1 * W20_KNOTS[turbulence] * KNOT
    sigma_uv = sigma_w / (0.177 + 0.000823 * h) ** 0.4
    return np.stack((sigma_uv, sigma_uv, np.full_like(h, sigma_w)), axis=-1)


def dryden_scale_lengths(altitude_m) -> np.ndarray:
    """Scale lengths (L_u, L_v, L_w), m, at altitude h (m, above ground); (...) -> (..., 3)."""
    h = _altitude_ft(altitude_m)
    l_uv = h / (0.177 + 0.000823 * h) ** 1.2
    return np.stack((l_uv, l_uv, h), axis=-1) * FT


def gust_axes(mean) -> np.ndarray:
    """(3, 3) rows: unit vectors of u (along the horizontal mean wind), v (across), w (down),
    in the inertial NED frame; u = +x when the horizontal mean is zero."""
    mean = np.asarray(mean, dtype=float)
    horizontal = float(np.hypot(mean[0], mean[1]))
    if horizontal < 1e-9:
        cos, sin = 1.0, 0.0
    else:
        cos, sin = mean[0] / horizontal, mean[1] / horizontal
    return np.array([[cos, sin, 0.0], [-sin, cos, 0.0], [0.0, 0.0, 1.0]])


class WindField:
    """The wind velocity at every agent, step by step.

    Args:
        config: the scenario's ``[wind]`` table.
        n_agents: N; every agent gets independent turbulence.
        dt: s, the time between two consecutive steps of :meth:`sample`.

    Call :meth:`sample` with steps 0, 1, 2, ... (a repeated step returns the same wind; a skipped
    step advances the filters through it with the latest positions and velocities; going
    back is an error). The result depends only on the config, N, dt and the positions and
    velocities passed in.
    """

    def __init__(self, config: WindConfig, n_agents: int, dt: float) -> None:
        if n_agents < 1:
            raise ValueError("n_agents must be at least 1")
        if not dt > 0:
            raise ValueError("dt must be positive")
        self.config = config
        self.n_agents = n_agents
        self.dt = float(dt)
        self.mean = np.asarray(config.mean, dtype=float)
        self.turbulence = Turbulence(config.turbulence)
        self.axes = gust_axes(self.mean)  # (3, 3), rows u, v, w
        self._rng = np.random.default_rng(config.seed)
        self._step = -1
        self._wind = np.tile(self.mean, (n_agents, 1))
        if self.turbulence is not Turbulence.NONE:
            # Normalised filter states: u (N,), v and w (N, 2) each [xi, dxi/ds].
            self._u = self._rng.standard_normal(n_agents)
            self._vw = 0.5 * self._rng.standard_normal((n_agents, 2, 2))  # [:, component, state]

    @property
    def step(self) -> int:
        """The last step sampled (-1 before the first call)."""
        return self._step

    def time_constants(self, positions: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """T = L / V (s) of the u, v, w filters, (N, 3), for these positions and velocities."""
        positions = np.asarray(positions, dtype=float).reshape(self.n_agents, 3)
        velocities = np.asarray(velocities, dtype=float).reshape(self.n_agents, 3)
        airspeed = np.maximum(np.linalg.norm(self.mean - velocities, axis=1), MIN_AIRSPEED)
        return dryden_scale_lengths(-positions[:, 2]) / airspeed[:, None]

    def sigmas(self, positions: np.ndarray) -> np.ndarray:
        """(sigma_u, sigma_v, sigma_w) (m/s) at each agent's altitude, (N, 3)."""
        positions = np.asarray(positions, dtype=float).reshape(self.n_agents, 3)
        return dryden_sigmas(-positions[:, 2], self.turbulence)

    def sample(self, step: int, positions: np.ndarray, velocities: np.ndarray) -> np.ndarray:
        """Inertial wind velocity (N, 3), m/s, at every agent at control step ``step``.

        positions, velocities: (N, 3) inertial (NED), m and m/s; they set the altitude (hence
        the intensities and scale lengths) and the airspeed of the frozen-turbulence model.
        """
        step = int(step)
        if step < self._step:
            raise ValueError(f"wind already sampled at step {self._step}; cannot go back to {step}")
        if step == self._step:
            return self._wind.copy()
        if self.turbulence is Turbulence.NONE:
            self._step = step
            return self._wind.copy()
        tau = self.time_constants(positions, velocities)  # (N, 3)
        for _ in range(step - self._step - (1 if self._step < 0 else 0)):
            self._advance(self.dt / tau)
        self._step = step
        self._wind = self.mean + self._gusts(positions) @ self.axes
        return self._wind.copy()

    def _gusts(self, positions: np.ndarray) -> np.ndarray:
        """Gusts (u, v, w), m/s, (N, 3), in the gust axes."""
        unit = np.column_stack((self._u, self._vw[:, :, 0] + _SQRT3 * self._vw[:, :, 1]))
        return self.sigmas(positions) * unit

    def _advance(self, a: np.ndarray) -> None:
        """One exact step of dt = a * T for every filter; a (N, 3) in units of each T."""
        noise = self._rng.standard_normal((self.n_agents, 5))
        # u: first order, unit stationary variance.
        rho = np.exp(-a[:, 0])
        self._u = rho * self._u + np.sqrt(-np.expm1(-2.0 * a[:, 0])) * noise[:, 0]
        # v, w: xi'' + 2 xi' + xi = white, stationary covariance I/4; Phi = e^{-a}[[1+a, a], [-a, 1-a]].
        av = a[:, 1:]  # (N, 2)
        e = np.exp(-av)
        p11, p12, p21, p22 = e * (1 + av), e * av, -e * av, e * (1 - av)
        x1, x2 = self._vw[:, :, 0], self._vw[:, :, 1]
        new1 = p11 * x1 + p12 * x2
        new2 = p21 * x1 + p22 * x2
        # Q = (I - Phi Phi^T) / 4 in closed form (written to avoid cancellation at small a),
        # factored by Cholesky (2 x 2).
        e2 = e * e
        q11 = 0.25 * (-np.expm1(-2.0 * av) - e2 * 2.0 * av * (1.0 + av))  # ~ a^3 / 3
        q12 = 0.5 * av**2 * e2
        q22 = 0.25 * (-np.expm1(-2.0 * av) + e2 * 2.0 * av * (1.0 - av))
        l11 = np.sqrt(np.maximum(q11, 0.0))
        l21 = np.divide(q12, l11, out=np.zeros_like(q12), where=l11 > 0)
        l22 = np.sqrt(np.maximum(q22 - l21**2, 0.0))
        n1, n2 = noise[:, 1:3], noise[:, 3:5]
        self._vw = np.stack((new1 + l11 * n1, new2 + l21 * n1 + l22 * n2), axis=-1)
