"""The "real" plant, eqs. (1)-(3), checked against known answers and conserved quantities.

Independent references used here: the ZYX composition Rz Ry Rx, the kinematic identity
R^T dR/dt = [omega_B]x, Euler's rigid-body equations written out component by component,
free fall z = g t^2 / 2, conservation of inertial angular momentum R I omega and of the
rotational energy of a torque-free body, and eq. (4) / (5a)-(5c) for the inertial acceleration.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarmpc.dynamics import STATE_DIM, TABLE_I, S, Vehicle, state_derivative, swarm_derivative
from swarmpc.dynamics.integrators import Integrator, PlantInputs, plant_step
from swarmpc.dynamics.prediction import CondensedAxis
from swarmpc.dynamics.rigid_body import euler_rate_matrices, rotation_matrices

G = 9.81
EZ = np.array([0.0, 0.0, 1.0])


# -- independent building blocks ------------------------------------------------------------
def rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def R_of(state: np.ndarray) -> np.ndarray:
    return rz(state[S.PSI]) @ ry(state[S.THETA]) @ rx(state[S.PHI])


def make_state(pos=(0, 0, 0), ang=(0, 0, 0), vel_b=(0, 0, 0), rate_b=(0, 0, 0)) -> np.ndarray:
    s = np.zeros(STATE_DIM)
    s[S.X : S.Z + 1] = pos
    s[S.PHI : S.PSI + 1] = ang
    s[S.U : S.W + 1] = vel_b
    s[S.P : S.R + 1] = rate_b
    return s


def random_states(rng: np.random.Generator, n: int, max_angle: float = 0.6, position: float = 5.0,
                  velocity: float = 3.0, rate: float = 2.0) -> np.ndarray:
    """(n, 12) states uniform within the given spans (m, rad, m/s, rad/s); yaw anywhere.
    Shared by the plant and integrator tests."""
    s = np.zeros((n, STATE_DIM))
    s[:, S.X : S.Z + 1] = rng.uniform(-position, position, (n, 3))
    s[:, S.PHI : S.THETA + 1] = rng.uniform(-max_angle, max_angle, (n, 2))
    s[:, S.PSI] = rng.uniform(-np.pi, np.pi, n)
    s[:, S.U : S.W + 1] = rng.uniform(-velocity, velocity, (n, 3))
    s[:, S.P : S.R + 1] = rng.uniform(-rate, rate, (n, 3))
    return s


def integrate(state: np.ndarray, thrust: float, torque, t_end: float, dt: float, method, vehicle=TABLE_I):
    """Hold the inputs and integrate one agent from 0 to t_end in intervals dt; returns (n+1, 12)."""
    states = state.reshape(1, -1).copy()
    inputs = PlantInputs(np.array([thrust], dtype=float), np.asarray(torque, dtype=float).reshape(1, 3))
    out = [states[0].copy()]
    for _ in range(int(round(t_end / dt))):
        states = plant_step(states, inputs, dt, vehicle, method)
        out.append(states[0].copy())
    return np.array(out)


# -- hover and free fall --------------------------------------------------------------------
@pytest.mark.parametrize("psi", [0.0, 0.7, -2.5])
def test_hover_is_an_equilibrium(psi):
    state = make_state(pos=(1.0, -2.0, -3.0), ang=(0.0, 0.0, psi))
    d = state_derivative(state, TABLE_I.mass * G, np.zeros(3))
    np.testing.assert_allclose(d, np.zeros(STATE_DIM), atol=1e-12)
    # heavier vehicle: hover thrust scales with the mass
    heavy = Vehicle(mass=2.5)
    d = state_derivative(state, 2.5 * G, np.zeros(3), heavy)
    np.testing.assert_allclose(d, np.zeros(STATE_DIM), atol=1e-12)
    assert heavy.hover_thrust == pytest.approx(2.5 * G)
    # and Table I thrust on the heavy vehicle is not enough: it sinks (NED: z' ' > 0)
    d = state_derivative(state, TABLE_I.mass * G, np.zeros(3), heavy)
    assert d[S.W] == pytest.approx(G - G / 2.5)


@pytest.mark.parametrize("method", [Integrator.RK45, Integrator.RK4])
def test_hover_stays_put_for_one_second(method):
    state = make_state(pos=(1.0, -2.0, -3.0), ang=(0.0, 0.0, 0.4))
    traj = integrate(state, TABLE_I.hover_thrust, np.zeros(3), 1.0, 0.02, method)
    np.testing.assert_allclose(traj, np.tile(state, (traj.shape[0], 1)), atol=1e-9)


@pytest.mark.parametrize("method", [Integrator.RK45, Integrator.RK4])
def test_free_fall_zero_thrust(method):
    start = make_state(pos=(0.5, -0.5, -10.0))
    traj = integrate(start, 0.0, np.zeros(3), 1.0, 0.05, method)
    t = np.arange(traj.shape[0]) * 0.05
    np.testing.assert_allclose(traj[:, S.Z], -10.0 + 0.5 * G * t**2, atol=1e-9)  # NED: z grows
    np.testing.assert_allclose(traj[:, S.W], G * t, atol=1e-9)
    np.testing.assert_allclose(traj[:, [S.X, S.Y]], np.tile([0.5, -0.5], (t.size, 1)), atol=1e-12)
    np.testing.assert_allclose(traj[:, S.PHI : S.PSI + 1], 0.0, atol=1e-12)


def test_free_fall_one_long_rk45_interval():
    out = plant_step(make_state().reshape(1, -1), PlantInputs(np.zeros(1), np.zeros((1, 3))), 2.0,
                     TABLE_I, Integrator.RK45)[0]
    assert out[S.Z] == pytest.approx(0.5 * G * 4.0, abs=1e-8)
    assert out[S.W] == pytest.approx(2.0 * G, abs=1e-8)


# -- rotation and Euler-rate matrices ------------------------------------------------------
def test_rotation_matrix_orthonormal_and_zyx():
    rng = np.random.default_rng(1)
    phi = rng.uniform(-np.pi / 2, np.pi / 2, 200)
    theta = rng.uniform(-np.pi / 2, np.pi / 2, 200)
    psi = rng.uniform(-np.pi, np.pi, 200)
    rots = rotation_matrices(phi, theta, psi)
    assert rots.shape == (200, 3, 3)
    eye = np.broadcast_to(np.eye(3), rots.shape)
    np.testing.assert_allclose(rots @ np.swapaxes(rots, 1, 2), eye, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rots), 1.0, atol=1e-12)
    for i in range(200):
        expected = rz(psi[i]) @ ry(theta[i]) @ rx(phi[i])
        np.testing.assert_allclose(rots[i], expected, atol=1e-12)
        # element (3,3) is c_phi c_theta, not the paper's printed c_phi t_theta
        assert rots[i, 2, 2] == pytest.approx(np.cos(phi[i]) * np.cos(theta[i]), abs=1e-12)


def test_rotation_matrix_broadcasts_over_extra_dims():
    rng = np.random.default_rng(2)
    ang = rng.uniform(-1, 1, (3, 4, 5))
    rots = rotation_matrices(ang[0], ang[1], ang[2])
    assert rots.shape == (4, 5, 3, 3)
    np.testing.assert_allclose(rots[2, 3], rz(ang[2, 2, 3]) @ ry(ang[1, 2, 3]) @ rx(ang[0, 2, 3]), atol=1e-12)


def test_euler_rate_matrix_is_the_kinematics_of_R():
    """With [phi' theta' psi'] = T omega_B, R^T dR/dt must equal [omega_B]x."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        ang = np.array([rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)])
        omega = rng.uniform(-2, 2, 3)
        T = euler_rate_matrices(np.array(ang[0]), np.array(ang[1]))
        rates = T @ omega
        h = 1e-6
        r_plus = rz(ang[2] + h * rates[2]) @ ry(ang[1] + h * rates[1]) @ rx(ang[0] + h * rates[0])
        r_minus = rz(ang[2] - h * rates[2]) @ ry(ang[1] - h * rates[1]) @ rx(ang[0] - h * rates[0])
        r_dot = (r_plus - r_minus) / (2 * h)
        R = rz(ang[2]) @ ry(ang[1]) @ rx(ang[0])
        np.testing.assert_allclose(R.T @ r_dot, skew(omega), atol=1e-7)


def test_euler_rate_matrix_is_identity_at_level_attitude():
    np.testing.assert_allclose(euler_rate_matrices(np.array(0.0), np.array(0.0)), np.eye(3), atol=1e-15)
    small = euler_rate_matrices(np.array(0.01), np.array(-0.01))
    np.testing.assert_allclose(small, np.eye(3), atol=0.011)  # small-angle assumption of Sec. II


# -- derivative structure --------------------------------------------------------------------
def test_translational_acceleration_is_eq_4():
    """Inertial acceleration d(R v_B)/dt = R (v_B' + omega x v_B) = g e_z - f R e_z / m (eq. 4)."""
    rng = np.random.default_rng(4)
    veh = Vehicle(mass=1.3)
    for state in random_states(rng, 40):
        f = rng.uniform(0, 20)
        tau = rng.uniform(-0.1, 0.1, 3)
        d = state_derivative(state, f, tau, veh)
        R = R_of(state)
        v_b, w = state[S.U : S.W + 1], state[S.P : S.R + 1]
        np.testing.assert_allclose(d[S.X : S.Z + 1], R @ v_b, atol=1e-12)  # (1a)
        acc = R @ (d[S.U : S.W + 1] + np.cross(w, v_b))
        np.testing.assert_allclose(acc, G * EZ - f * (R @ EZ) / veh.mass, atol=1e-10)


def test_rotational_dynamics_are_eulers_equations():
    rng = np.random.default_rng(5)
    veh = Vehicle(inertia=(8e-3, 9e-3, 14.2e-3))
    ix, iy, iz = veh.inertia
    for state in random_states(rng, 40):
        tau = rng.uniform(-0.2, 0.2, 3)
        d = state_derivative(state, 9.0, tau, veh)
        p, q, r = state[S.P : S.R + 1]
        np.testing.assert_allclose(d[S.P], ((iy - iz) * q * r + tau[0]) / ix, rtol=1e-12)
        np.testing.assert_allclose(d[S.Q], ((iz - ix) * p * r + tau[1]) / iy, rtol=1e-12)
        np.testing.assert_allclose(d[S.R], ((ix - iy) * p * q + tau[2]) / iz, rtol=1e-12)
        T = euler_rate_matrices(np.array(state[S.PHI]), np.array(state[S.THETA]))
        np.testing.assert_allclose(d[S.PHI : S.PSI + 1], T @ state[S.P : S.R + 1], atol=1e-12)  # (1b)


def test_batched_derivative_matches_single_agent():
    rng = np.random.default_rng(6)
    states = random_states(rng, 7)
    thrust = rng.uniform(0, 15, 7)
    torque = rng.uniform(-0.1, 0.1, (7, 3))
    veh = Vehicle(mass=0.9, inertia=(7e-3, 9e-3, 13e-3))
    batch = swarm_derivative(states, thrust, torque, veh)
    assert batch.shape == (7, STATE_DIM)
    for i in range(7):
        np.testing.assert_allclose(batch[i], state_derivative(states[i], thrust[i], torque[i], veh), atol=0)
    # default vehicle is Table I
    np.testing.assert_allclose(
        swarm_derivative(states, thrust, torque), swarm_derivative(states, thrust, torque, Vehicle()), atol=0
    )


# -- conserved quantities of a torque-free rigid body ---------------------------------------
def test_torque_free_spin_conserves_momentum_and_energy():
    rng = np.random.default_rng(7)
    veh = Vehicle(inertia=(8e-3, 9e-3, 14.2e-3))
    inertia = np.diag(veh.inertia)
    # a spin mostly about the major axis (stable) keeps the Euler angles far from gimbal lock
    omega0 = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(2.0, 3.0)])
    start = make_state(ang=(0.1, -0.05, 0.3), rate_b=omega0)
    traj = integrate(start, 0.0, np.zeros(3), 3.0, 0.25, Integrator.RK45, veh)

    def invariants(s):
        w = s[S.P : S.R + 1]
        return R_of(s) @ inertia @ w, 0.5 * w @ inertia @ w

    l0, e0 = invariants(traj[0])
    for s in traj[1:]:
        l, e = invariants(s)
        np.testing.assert_allclose(l, l0, rtol=0, atol=1e-7 * np.linalg.norm(l0))
        assert e == pytest.approx(e0, rel=1e-7)
    # the body rates really did change (asymmetric inertia), so this is not a trivial spin
    assert np.ptp(traj[:, S.P]) > 0.1
    assert np.max(np.abs(traj[:, S.THETA])) < 1.2


def test_pure_yaw_spin_integrates_psi_linearly():
    start = make_state(rate_b=(0.0, 0.0, 1.5))
    traj = integrate(start, TABLE_I.hover_thrust, np.zeros(3), 1.0, 0.1, Integrator.RK4)
    t = np.arange(traj.shape[0]) * 0.1
    np.testing.assert_allclose(traj[:, S.PSI], 1.5 * t, atol=1e-10)
    np.testing.assert_allclose(traj[:, S.X : S.Z + 1], 0.0, atol=1e-10)


# -- integrators -----------------------------------------------------------------------------
def test_rk4_and_rk45_agree_over_a_short_horizon():
    rng = np.random.default_rng(8)
    states = random_states(rng, 3, max_angle=0.3)
    states[:, S.P : S.R + 1] *= 0.5
    inputs = PlantInputs(rng.uniform(8, 12, 3), rng.uniform(-0.01, 0.01, (3, 3)))
    a = states.copy()
    b = states.copy()
    for _ in range(50):  # 0.2 s in 4 ms steps (the inner-loop rate)
        a = plant_step(a, inputs, 0.004, TABLE_I, Integrator.RK4)
        b = plant_step(b, inputs, 0.004, TABLE_I, "rk45")
    np.testing.assert_allclose(a, b, atol=1e-7)
    assert np.max(np.abs(a - states)) > 0.1  # the states did move


def test_rk4_converges_at_fourth_order():
    rng = np.random.default_rng(9)
    state = random_states(rng, 1, max_angle=0.3)
    inputs = PlantInputs(np.array([11.0]), np.array([[0.02, -0.01, 0.005]]))
    ref = plant_step(state, inputs, 0.2, TABLE_I, Integrator.RK45)

    def rk4(n):
        s = state.copy()
        for _ in range(n):
            s = plant_step(s, inputs, 0.2 / n, TABLE_I, Integrator.RK4)
        return np.max(np.abs(s - ref))

    e1, e2 = rk4(5), rk4(10)
    assert e2 < e1 / 10  # 2^4 = 16 in the limit


def test_plant_step_is_batched_per_agent():
    rng = np.random.default_rng(10)
    states = random_states(rng, 3, max_angle=0.3)
    thrust = np.array([9.0, 10.0, 11.0])
    torque = rng.uniform(-0.01, 0.01, (3, 3))
    together = plant_step(states, PlantInputs(thrust, torque), 0.02, TABLE_I, Integrator.RK45)
    for i in range(3):
        alone = plant_step(states[i : i + 1], PlantInputs(thrust[i : i + 1], torque[i : i + 1]), 0.02,
                           TABLE_I, Integrator.RK45)
        np.testing.assert_allclose(together[i], alone[0], atol=1e-8)


# -- plant versus the MPC's prediction model (5a)-(5c), (7), (14)-(15) -----------------------
def test_plant_acceleration_matches_prediction_model_5abc():
    rng = np.random.default_rng(11)
    m = TABLE_I.mass
    for _ in range(30):
        phi, theta = rng.uniform(-0.15, 0.15, 2)
        psi = rng.uniform(-np.pi, np.pi)
        f = rng.uniform(5, 15)
        state = make_state(ang=(phi, theta, psi), vel_b=rng.uniform(-1, 1, 3))
        d = state_derivative(state, f, np.zeros(3))
        acc = R_of(state) @ d[S.U : S.W + 1]  # omega = 0
        cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
        u_x = cf * cp * st + sf * sp  # (11a)
        u_y = cf * sp * st - cp * sf  # (11b)
        np.testing.assert_allclose(acc[0], -f / m * u_x, atol=1e-12)  # (5a)
        np.testing.assert_allclose(acc[1], -f / m * u_y, atol=1e-12)  # (5b)
        np.testing.assert_allclose(acc[2], G - f / m * cf * ct, atol=1e-12)  # (5c)


def test_one_control_step_of_plant_vs_forward_euler_model():
    """At zero body rates the attitude stays fixed, so the plant's inertial acceleration is constant:
    over Ts the velocity is exactly the model's v + beta u + gamma, and the position differs from
    forward Euler by exactly Ts^2 a / 2."""
    ts, m, f = 0.02, TABLE_I.mass, 10.5
    phi, theta, psi = 0.05, -0.08, 0.0
    v_i0 = np.array([0.4, -0.2, 0.1])
    R = rz(psi) @ ry(theta) @ rx(phi)
    start = make_state(pos=(1.0, 2.0, -1.0), ang=(phi, theta, psi), vel_b=R.T @ v_i0)
    end = plant_step(start.reshape(1, -1), PlantInputs(np.array([f]), np.zeros((1, 3))), ts, TABLE_I, "rk45")[0]
    v_i1 = rz(end[S.PSI]) @ ry(end[S.THETA]) @ rx(end[S.PHI]) @ end[S.U : S.W + 1]
    np.testing.assert_allclose(end[S.PHI : S.PSI + 1], (phi, theta, psi), atol=1e-12)

    u_x = np.cos(phi) * np.sin(theta)  # psi = 0
    u_y = -np.sin(phi)
    beta_xy = -ts * f / m  # B_k of (14)-(15)
    beta_z = -(ts / m) * np.cos(phi) * np.cos(theta)  # B_k of (7)
    axis = CondensedAxis(ts, 1, 1)
    for k, (u, beta, gamma) in enumerate([(u_x, beta_xy, 0.0), (u_y, beta_xy, 0.0), (f, beta_z, ts * G)]):
        p_model, v_model = axis.free_response(start[k], v_i0[k], u, beta, gamma)
        assert v_i1[k] == pytest.approx(v_model[0], abs=1e-9)
        acc = (v_model[0] - v_i0[k]) / ts
        assert end[k] == pytest.approx(p_model[0] + 0.5 * ts**2 * acc, abs=1e-9)
