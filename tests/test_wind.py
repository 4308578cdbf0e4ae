"""Wind: steady mean plus Dryden turbulence (MIL-F-8785C low altitude), per agent, seeded."""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc.dynamics import Vehicle, swarm_derivative
from swarmpc.dynamics.state import STATE_DIM, S
from swarmpc.dynamics.wind import (
    FT,
    KNOT,
    MIN_AIRSPEED,
    WindField,
    dryden_scale_lengths,
    dryden_sigmas,
    gust_axes,
)
from swarmpc.scenario.schema import Turbulence, WindConfig

ALT = 3.0  # m above ground (NED z = -3)


def run(config: WindConfig, n: int, dt: float, steps: int, altitude: float = ALT, velocity=(0.0, 0.0, 0.0)):
    field = WindField(config, n, dt)
    pos = np.zeros((n, 3))
    pos[:, 2] = -altitude
    vel = np.tile(np.asarray(velocity, dtype=float), (n, 1))
    return field, np.array([field.sample(k, pos, vel) for k in range(steps)])  # (K, N, 3)


def test_intensities_and_scale_lengths_follow_mil_f_8785c():
    for kind, w20 in (("light", 15.0), ("moderate", 30.0), ("severe", 45.0)):
        s = dryden_sigmas(1000 * FT, kind)  # at 1000 ft the three intensities are equal
        np.testing.assert_allclose(s, 0.1 * w20 * KNOT, rtol=1e-2)
        s = dryden_sigmas(50 * FT, kind)
        assert s[2] == pytest.approx(0.1 * w20 * KNOT)
        assert s[0] == s[1] == pytest.approx(s[2] / (0.177 + 0.000823 * 50) ** 0.4)
    np.testing.assert_array_equal(dryden_sigmas(ALT, "none"), 0.0)
    lengths = dryden_scale_lengths(200 * FT) / FT
    np.testing.assert_allclose(lengths, [200 / (0.177 + 0.000823 * 200) ** 1.2] * 2 + [200.0], rtol=1e-12)
    np.testing.assert_allclose(dryden_scale_lengths(1000 * FT) / FT, 1000.0, rtol=1e-2)
    # clamped to [10 ft, 1000 ft]: on the ground the 10 ft values apply
    np.testing.assert_array_equal(dryden_scale_lengths(0.0), dryden_scale_lengths(10 * FT))
    np.testing.assert_array_equal(dryden_sigmas(-5.0, "severe"), dryden_sigmas(10 * FT, "severe"))
    assert dryden_sigmas(np.array([1.0, 2.0]), "light").shape == (2, 3)


def test_none_is_exactly_the_mean():
    cfg = WindConfig(mean=(1.5, -2.0, 0.25), turbulence="none", seed=4)
    field = WindField(cfg, 3, 0.02)
    rng = np.random.default_rng(0)
    for k in range(50):
        w = field.sample(k, rng.normal(size=(3, 3)), rng.normal(size=(3, 3)))
        assert w.shape == (3, 3)
        np.testing.assert_array_equal(w, np.tile([1.5, -2.0, 0.25], (3, 1)))


def test_reproducible_by_seed_and_independent_per_agent():
    cfg = WindConfig(mean=(2.0, 0.0, 0.0), turbulence=Turbulence.MODERATE, seed=7)
    _, a = run(cfg, 3, 0.02, 300)
    _, b = run(cfg, 3, 0.02, 300)
    np.testing.assert_array_equal(a, b)
    _, c = run(cfg.model_copy(update={"seed": 8}), 3, 0.02, 300)
    assert not np.allclose(a, c)
    assert not np.allclose(a[:, 0], a[:, 1])  # every agent has its own gusts
    corr = np.corrcoef(a[:, 0, 0], a[:, 1, 0])[0, 1]
    assert abs(corr) < 0.5


def test_repeated_step_is_the_same_and_going_back_is_an_error():
    field = WindField(WindConfig(turbulence="light"), 2, 0.02)
    pos, vel = np.zeros((2, 3)), np.zeros((2, 3))
    w0 = field.sample(0, pos, vel)
    np.testing.assert_array_equal(field.sample(0, pos, vel), w0)
    w1 = field.sample(1, pos, vel)
    assert not np.array_equal(w0, w1) and field.step == 1
    with pytest.raises(ValueError):
        field.sample(0, pos, vel)
    # skipping a step advances through it: same as sampling every step with the same inputs
    a, b = WindField(WindConfig(turbulence="light"), 2, 0.02), WindField(WindConfig(turbulence="light"), 2, 0.02)
    for k in range(4):
        a.sample(k, pos, vel)
    b.sample(0, pos, vel)
    np.testing.assert_array_equal(a.sample(4, pos, vel), b.sample(4, pos, vel))


@pytest.fixture(scope="module")
def long_run():
    """8 agents, 1000 s at 20 Hz, 10 m/s mean wind along 30 deg, 3 m altitude."""
    heading = np.deg2rad(30.0)
    cfg = WindConfig(mean=(10 * np.cos(heading), 10 * np.sin(heading), 0.0), turbulence="moderate", seed=11)
    dt = 0.05
    field, wind = run(cfg, 8, dt, 20000)
    gusts = (wind - np.asarray(cfg.mean)) @ field.axes.T  # (K, N, 3) in u, v, w
    return field, gusts, dt


def test_sample_sigma_matches_the_model(long_run):
    field, gusts, _ = long_run
    sigma = dryden_sigmas(ALT, "moderate")
    measured = np.sqrt(np.mean(gusts**2, axis=(0, 1)))
    np.testing.assert_allclose(measured, sigma, rtol=0.15)
    for i in range(gusts.shape[1]):  # and per agent
        np.testing.assert_allclose(gusts[:, i].std(axis=0), sigma, rtol=0.15)
    np.testing.assert_allclose(gusts.mean(axis=(0, 1)), 0.0, atol=0.15 * sigma.max())


def autocorrelation(x: np.ndarray, lag: int) -> float:
    """Normalised autocorrelation of (K, N) at ``lag`` steps, pooled over the N series."""
    return float(np.mean(x[:-lag] * x[lag:]) / np.mean(x * x)) if lag else 1.0


def test_correlation_time_is_l_over_v(long_run):
    """R_u(tau) = exp(-tau/T), R_v,w(tau) = (1 - tau/2T) exp(-tau/T), T = L / V."""
    field, gusts, dt = long_run
    tau = dryden_scale_lengths(ALT) / 10.0  # V = |mean - 0| = 10 m/s
    pos = np.tile([0.0, 0.0, -ALT], (8, 1))
    np.testing.assert_allclose(field.time_constants(pos, np.zeros((8, 3))), np.tile(tau, (8, 1)))
    for c in range(3):
        for m in (0.5, 1.0, 2.0):
            lag = int(round(m * tau[c] / dt))
            expected = np.exp(-lag * dt / tau[c]) * (1.0 if c == 0 else 1 - lag * dt / (2 * tau[c]))
            assert autocorrelation(gusts[:, :, c], lag) == pytest.approx(expected, abs=0.06), (c, m)
    # integral time scale of u equals T_u within 20 %
    lags = np.arange(0, int(5 * tau[0] / dt))
    integral = dt * sum(autocorrelation(gusts[:, :, 0], int(k)) for k in lags)
    assert integral == pytest.approx(tau[0], rel=0.2)


def test_spectrum_has_the_dryden_corner():
    """u's power spectrum is flat below 1/T and falls as f^-2 above it."""
    cfg = WindConfig(mean=(10.0, 0.0, 0.0), turbulence="light", seed=5)
    dt = 0.1
    field, wind = run(cfg, 8, dt, 16384)
    u = (wind - np.asarray(cfg.mean))[:, :, 0]
    spec = np.mean(np.abs(np.fft.rfft(u, axis=0)) ** 2, axis=1)
    freq = np.fft.rfftfreq(u.shape[0], dt) * 2 * np.pi  # rad/s
    t_u = dryden_scale_lengths(ALT)[0] / 10.0

    model = 1.0 / (1.0 + (freq * t_u) ** 2)  # |H_u|^2 up to a constant

    def ratio(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
        """Mean power in band a over band b (bands in units of 1/T): measured, model."""
        sa = (freq > a[0] / t_u) & (freq < a[1] / t_u)
        sb = (freq > b[0] / t_u) & (freq < b[1] / t_u)
        return spec[sa].mean() / spec[sb].mean(), model[sa].mean() / model[sb].mean()

    low, corner, high = (0.0, 0.3), (0.7, 1.4), (7.0, 14.0)
    measured, expected = ratio(corner, low)
    assert measured == pytest.approx(expected, rel=0.3)  # about 1/2 at the corner
    measured, expected = ratio(high, corner)
    assert measured == pytest.approx(expected, rel=0.3)  # -20 dB per decade above it


def test_gusts_are_aligned_with_the_mean_wind_and_sigma_follows_altitude():
    axes = gust_axes((0.0, 3.0, 0.0))
    np.testing.assert_allclose(axes, [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(gust_axes((0.0, 0.0, 1.0)), np.eye(3))
    cfg = WindConfig(mean=(0.0, 10.0, 0.0), turbulence="severe", seed=2)
    _, wind = run(cfg, 6, 0.05, 8000, altitude=60.0)
    sig = dryden_sigmas(60.0, "severe")
    std = (wind - np.asarray(cfg.mean)).std(axis=0).mean(axis=0)
    np.testing.assert_allclose(std, [sig[1], sig[0], sig[2]], rtol=0.2)  # u along +y


def test_airspeed_is_floored():
    field = WindField(WindConfig(turbulence="light"), 1, 0.02)
    tau = field.time_constants(np.array([[0.0, 0.0, -ALT]]), np.zeros((1, 3)))
    np.testing.assert_allclose(tau[0], dryden_scale_lengths(ALT) / MIN_AIRSPEED)


def test_wind_drives_the_plant_through_drag():
    n = 2
    states = np.zeros((n, STATE_DIM))
    veh = Vehicle(drag=0.2)
    field = WindField(WindConfig(mean=(3.0, 0.0, 0.0), drag=0.2), n, 0.02)
    wind = field.sample(0, states[:, :3], np.zeros((n, 3)))
    calm = swarm_derivative(states, np.full(n, veh.hover_thrust), np.zeros((n, 3)), veh)
    windy = swarm_derivative(states, np.full(n, veh.hover_thrust), np.zeros((n, 3)), veh, wind=wind)
    acc = windy - calm
    np.testing.assert_allclose(acc[:, S.U], 0.2 * 3.0 / veh.mass)  # body u = inertial x at zero attitude
