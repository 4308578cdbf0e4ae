"""Altitude and x-y LAMPCs, the QP back ends, the set-point inversion and closed-loop signs.

Independent references: prediction matrices stacked here from A, B, G; numpy least squares and
KKT solves for the unconstrained / equality-constrained problems; quadprog (Goldfarb-Idnani) for
the inequality-constrained QPs; eqs. (11a)-(11b) for the set-points; the plant's own direction of
motion for the signs.
"""

from __future__ import annotations

import numpy as np
import pytest

import swarmpc
from swarmpc.control.altitude import AltitudeMPC, Fallback
from swarmpc.control.planar import PlanarMPC
from swarmpc.control.qp import DAQPSolver, QPStatus, QuadraticProgram, SLSQPSolver
from swarmpc.kernels.setpoints import attitude_setpoint
from swarmpc.kernels.tracking import cumulative_rows, tracking_terms
from swarmpc.coordination.constraints import HalfSpaces, KeepOuts, Kind, keepout_distances
from swarmpc.dynamics import TABLE_I, S
from swarmpc.dynamics.rigid_body import rotation_matrices
from swarmpc.scenario import load_scenario, loads_scenario, parse_scenario
from swarmpc.scenario.schema import AltitudeMPCConfig, AvoidanceConfig, PlanarMPCConfig
from solvers import assert_same_solution, cost_matrices, record_planar, solve_with_quadprog, stacked

TS = 0.02
G = 9.81


# -- independent prediction matrices ---------------------------------------------------------
def least_squares_moves(P0, Sp, V0, Sv, p_ref, v_ref, q1, q2, r):
    hc = Sp.shape[1]
    A = np.vstack((np.sqrt(q1) * Sp, np.sqrt(q2) * Sv, np.sqrt(r) * np.eye(hc)))
    b = np.concatenate((np.sqrt(q1) * (p_ref - P0), np.sqrt(q2) * (v_ref - V0), np.zeros(hc)))
    return np.linalg.lstsq(A, b, rcond=None)[0]


# -- quadprog as the reference solver -------------------------------------------------------
# -- scenarios -------------------------------------------------------------------------------
def single_agent(ref_start, duration=3.0) -> str:
    return f"""
name = "sign"
duration = {duration}
[reference]
type = "line"
start = [{ref_start[0]}, {ref_start[1]}, {ref_start[2]}]
velocity = [0.0, 0.0, 0.0]
[[agents]]
start = [0.0, 0.0, 0.0]
[simulation]
integrator = "rk4"
"""


def truncated(name: str, duration: float, **overrides):
    data = load_scenario(name).model_dump(mode="json")
    data["duration"] = duration
    for key, value in overrides.items():
        data[key] = value
    return parse_scenario(data)


# =============================================================================================
# tracking cost
# =============================================================================================
def test_tracking_terms_equal_the_cost():
    rng = np.random.default_rng(0)
    hp, hc = 12, 4
    gp, gv = rng.normal(size=(hp, hc)), rng.normal(size=(hp, hc))
    ep, ev = rng.normal(size=hp), rng.normal(size=hp)
    q1, q2, r = 1.5, 0.5, 0.01
    H, f = tracking_terms(gp, gv, ep, ev, q1, q2, r)

    def J(du):
        return q1 * np.sum((ep + gp @ du) ** 2) + q2 * np.sum((ev + gv @ du) ** 2) + r * du @ du

    c = J(np.zeros(hc))
    for _ in range(5):
        du = rng.normal(size=hc)
        assert 0.5 * du @ H @ du + f @ du + c == pytest.approx(J(du), rel=1e-12)
    np.testing.assert_allclose(cumulative_rows(3), [[1, 0, 0], [1, 1, 0], [1, 1, 1]])


# =============================================================================================
# altitude LAMPC, eqs. (8)-(10)
# =============================================================================================
def altitude_problem(rng, hp=40):
    z, zr = rng.uniform(-3, 0), rng.uniform(-1, 1)
    phi, theta = rng.uniform(-0.2, 0.2, 2)
    f_prev = rng.uniform(7, 13)
    t = TS * np.arange(1, hp + 1)
    z_ref = rng.uniform(-3, 0) + rng.uniform(-0.3, 0.3) * t
    z_rate_ref = np.gradient(z_ref, TS)
    return z, zr, phi, theta, f_prev, z_ref, z_rate_ref


def test_altitude_unconstrained_equals_least_squares():
    rng = np.random.default_rng(1)
    cfg = AltitudeMPCConfig(delta_bound=1e6, thrust_bound=1e6, terminal_constraints=False)
    mpc = AltitudeMPC(cfg, TS, TABLE_I, DAQPSolver())
    for _ in range(10):
        z, zr, phi, theta, f_prev, z_ref, zr_ref = altitude_problem(rng)
        beta = -(TS / TABLE_I.mass) * np.cos(phi) * np.cos(theta)
        P0, Sp, V0, Sv = stacked(TS, 40, 3, beta, TS * G, z, zr, f_prev)
        expected = least_squares_moves(P0, Sp, V0, Sv, z_ref, zr_ref, 2.0, 0.05, 0.01)
        out = mpc.update(z, zr, phi, theta, f_prev, z_ref, zr_ref)
        assert out.status is QPStatus.OPTIMAL and out.fallback is Fallback.NONE
        np.testing.assert_allclose(out.moves, expected, rtol=1e-6, atol=1e-6)
        assert out.u[0] == pytest.approx(f_prev + expected[0], abs=1e-6)
        np.testing.assert_allclose(out.positions, P0 + Sp @ expected, atol=1e-6)
        np.testing.assert_allclose(out.velocities, V0 + Sv @ expected, atol=1e-6)


def test_altitude_terminal_constraints_equal_kkt_solution():
    rng = np.random.default_rng(2)
    cfg = AltitudeMPCConfig(delta_bound=1e6, thrust_bound=1e6, terminal_constraints=True)
    mpc = AltitudeMPC(cfg, TS, TABLE_I, DAQPSolver())
    for _ in range(10):
        z, zr, phi, theta, f_prev, z_ref, zr_ref = altitude_problem(rng)
        zr_ref = np.full(40, rng.uniform(-0.2, 0.2))
        beta = -(TS / TABLE_I.mass) * np.cos(phi) * np.cos(theta)
        P0, Sp, V0, Sv = stacked(TS, 40, 3, beta, TS * G, z, zr, f_prev)
        H, f = cost_matrices(P0, Sp, V0, Sv, z_ref, zr_ref, 2.0, 0.05, 0.01)
        E = np.vstack((Sp[-1], Sv[-1]))  # (10g)-(10h)
        e = np.array([z_ref[-1] - P0[-1], zr_ref[-1] - V0[-1]])
        kkt = np.block([[H, E.T], [E, np.zeros((2, 2))]])
        expected = np.linalg.solve(kkt, np.concatenate((-f, e)))[:3]
        out = mpc.update(z, zr, phi, theta, f_prev, z_ref, zr_ref)
        assert out.fallback is Fallback.NONE
        np.testing.assert_allclose(out.moves, expected, rtol=1e-6, atol=1e-6)
        assert out.positions[-1] == pytest.approx(z_ref[-1], abs=1e-7)
        assert out.velocities[-1] == pytest.approx(zr_ref[-1], abs=1e-7)


def test_altitude_infeasible_terminal_falls_back_to_soft_penalty():
    """A 3 m step from rest cannot be reached in 0.8 s with |Δf| <= 5, |f| <= 20: soft fallback,
    whose solution is the bounded QP of J + w (e_z(Hp)^2 + ė_z(Hp)^2), solved here with quadprog."""
    cfg = AltitudeMPCConfig()
    mpc = AltitudeMPC(cfg, TS, TABLE_I, DAQPSolver())
    z_ref, zr_ref = np.full(40, -3.0), np.zeros(40)
    out = mpc.update(0.0, 0.0, 0.0, 0.0, G, z_ref, zr_ref)
    assert out.status is QPStatus.INFEASIBLE
    assert out.fallback is Fallback.SOFT
    P0, Sp, V0, Sv = stacked(TS, 40, 3, -TS, TS * G, 0.0, 0.0, G)
    H, f = cost_matrices(P0, Sp, V0, Sv, z_ref, zr_ref, 2.0, 0.05, 0.01)
    w = cfg.terminal_soft_weight
    H = H + 2 * w * (np.outer(Sp[-1], Sp[-1]) + np.outer(Sv[-1], Sv[-1]))
    f = f + 2 * w * (Sp[-1] * (P0[-1] - z_ref[-1]) + Sv[-1] * (V0[-1] - zr_ref[-1]))
    cum = np.tril(np.ones((3, 3)))
    qp = QuadraticProgram(H, f, np.full(3, -5.0), np.full(3, 5.0), cum, np.full(3, -20 - G),
                          np.full(3, 20 - G), np.zeros(3, dtype=bool))
    ref = solve_with_quadprog(qp)
    assert_same_solution(qp, out.moves, ref, first_moves=(0,))
    assert np.all(np.abs(out.moves) <= 5 + 1e-9)
    assert np.all(np.abs(G + np.cumsum(out.moves)) <= 20 + 1e-9)
    assert out.u[0] > G  # NED: the target is above, climbing needs more than hover thrust


def test_altitude_climb_needs_more_than_hover_thrust():
    mpc = AltitudeMPC(AltitudeMPCConfig(), TS, TABLE_I, DAQPSolver())
    up = mpc.update(0.0, 0.0, 0.0, 0.0, G, np.full(40, -1.0), np.zeros(40))  # target above (NED)
    assert up.u[0] > G
    down = mpc.update(0.0, 0.0, 0.0, 0.0, G, np.full(40, 1.0), np.zeros(40))
    assert down.u[0] < G
    hold = mpc.update(-1.0, 0.0, 0.0, 0.0, G, np.full(40, -1.0), np.zeros(40))
    assert hold.u[0] == pytest.approx(G, abs=1e-6)  # at the set-point, hover thrust is optimal
    tilted = mpc.update(-1.0, 0.0, 0.2, -0.1, G, np.full(40, -1.0), np.zeros(40))
    assert tilted.u[0] > G  # tilted: B_k shrinks by c_phi c_theta, more thrust to hold altitude


# =============================================================================================
# planar LAMPC, eqs. (11)-(18)
# =============================================================================================
def planar_problem(rng, hp=40, scale=0.05):
    pos = rng.uniform(-1, 1, 2)
    vel = rng.uniform(-0.1, 0.1, 2) * scale / 0.05
    f = rng.uniform(8, 12)
    u_prev = rng.uniform(-0.02, 0.02, 2)
    t = TS * np.arange(1, hp + 1)
    ref_p = pos + rng.uniform(-scale, scale, 2) + np.outer(t, rng.uniform(-scale, scale, 2))
    ref_v = np.gradient(ref_p, TS, axis=0)
    z_plan = np.full(hp, -1.0)
    return pos, vel, f, u_prev, ref_p, ref_v, z_plan


def planar_args(pos, vel, f, u_prev, ref_p, ref_v, z_plan, keep=None, half=None):
    keep = KeepOuts.empty() if keep is None else keep
    half = HalfSpaces.empty() if half is None else half
    around = np.column_stack((np.tile(pos, (ref_p.shape[0], 1)), z_plan))
    return (pos, vel, f, u_prev, ref_p, ref_v, z_plan, keep, half, around)


def test_planar_unconstrained_equals_least_squares_per_axis():
    rng = np.random.default_rng(3)
    cfg = PlanarMPCConfig(delta_bound=10.0, input_bound=0.99)
    mpc = PlanarMPC(cfg, AvoidanceConfig(), TS, TABLE_I, DAQPSolver())
    hc = cfg.control_horizon
    for _ in range(10):
        pos, vel, f, u_prev, ref_p, ref_v, z_plan = planar_problem(rng)
        beta = -TS * f / TABLE_I.mass
        expected = []
        for a in range(2):
            P0, Sp, V0, Sv = stacked(TS, 40, hc, beta, 0.0, pos[a], vel[a], u_prev[a])
            expected.append(least_squares_moves(P0, Sp, V0, Sv, ref_p[:, a], ref_v[:, a], 1.5, 0.5, 0.01))
        # the bounds really are inactive at the unconstrained optimum
        for a in range(2):
            assert np.all(np.abs(u_prev[a] + np.cumsum(expected[a])) < 0.9)
        out = mpc.update(*planar_args(pos, vel, f, u_prev, ref_p, ref_v, z_plan))
        assert out.status is QPStatus.OPTIMAL
        np.testing.assert_allclose(out.moves[:hc], expected[0], rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(out.moves[hc:], expected[1], rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(out.u, u_prev + [expected[0][0], expected[1][0]], atol=1e-7)
        assert out.slack == pytest.approx(0.0, abs=1e-9)
        P0x, Spx, _, _ = stacked(TS, 40, hc, beta, 0.0, pos[0], vel[0], u_prev[0])
        np.testing.assert_allclose(out.positions[:, 0], P0x + Spx @ expected[0], atol=1e-7)
        np.testing.assert_allclose(out.positions[:, 2], z_plan, atol=0)


def test_planar_bounds_hold_for_a_large_error():
    mpc = PlanarMPC(PlanarMPCConfig(), AvoidanceConfig(), TS, TABLE_I, DAQPSolver())
    pos, vel = np.zeros(2), np.zeros(2)
    u_prev = np.array([0.18, -0.19])
    ref_p = np.tile([10.0, -10.0], (40, 1))
    out = mpc.update(*planar_args(pos, vel, G, u_prev, ref_p, np.zeros((40, 2)), np.full(40, -1.0)))
    hc = 6
    for a, mv in enumerate((out.moves[:hc], out.moves[hc:])):
        assert np.all(np.abs(mv) <= 0.05 + 1e-9)
        assert np.all(np.abs(u_prev[a] + np.cumsum(mv)) <= 0.2 + 1e-9)
    # +x target: u_x must decrease (x'' = -f/m u_x), -y target: u_y must increase
    assert out.u[0] == pytest.approx(0.18 - 0.05, abs=1e-7)
    assert out.u[1] == pytest.approx(-0.19 + 0.05, abs=1e-7)


def test_planar_obstacle_keepout_is_respected_by_the_plan():
    """An obstacle straight ahead: the plan keeps |p(h) - c| >= r_ag + r_obs wherever the slack is 0."""
    mpc = PlanarMPC(PlanarMPCConfig(), AvoidanceConfig(), TS, TABLE_I, DAQPSolver())
    pos, vel = np.array([0.0, 0.0]), np.array([1.5, 0.0])
    ref_p = np.column_stack((1.5 * TS * np.arange(1, 41) + 0.5, np.zeros(40)))
    ref_v = np.tile([1.5, 0.0], (40, 1))
    z_plan = np.full(40, -1.0)
    center = np.array([2.2, 0.05, -1.0])
    keep = KeepOuts(np.arange(1, 41), np.tile(center, (40, 1)), np.full(40, 1.3), np.full(40, Kind.OBSTACLE))
    free = mpc.update(*planar_args(pos, vel, G, np.zeros(2), ref_p, ref_v, z_plan))
    assert keepout_distances(keep, free.positions).min() < 0  # without the rows it would hit
    out = mpc.update(*planar_args(pos, vel, G, np.zeros(2), ref_p, ref_v, z_plan, keep))
    d = keepout_distances(keep, out.positions)
    assert np.all(d >= -out.slack - 1e-6)
    assert out.slack < 1e-6  # this one is avoidable without slack
    assert np.all(np.abs(out.moves) <= 0.05 + 1e-9)


def test_planar_slsqp_path_agrees_with_daqp_without_keepouts():
    rng = np.random.default_rng(4)
    daqp_mpc = PlanarMPC(PlanarMPCConfig(), AvoidanceConfig(), TS, TABLE_I, DAQPSolver())
    slsqp_mpc = PlanarMPC(PlanarMPCConfig(), AvoidanceConfig(), TS, TABLE_I, SLSQPSolver())
    for _ in range(3):
        args = planar_args(*planar_problem(rng, scale=0.5))
        a, b = daqp_mpc.update(*args), slsqp_mpc.update(*args)
        assert b.status is QPStatus.OPTIMAL
        np.testing.assert_allclose(a.u, b.u, atol=1e-6)
        np.testing.assert_allclose(a.moves, b.moves, atol=1e-6)


# =============================================================================================
# bounds in closed loop (Table IV)
# =============================================================================================
def test_bounds_hold_in_every_solve_of_a_closed_loop_run():
    sc = truncated("case1", 2.0)
    sim = swarmpc.Simulation(sc)
    recorders = record_planar(sim)
    planned = []  # (u_prev (2,), moves (2 Hc,)) per planar solve
    thrusts = []  # (f_prev, moves (Hc,)) per altitude solve
    for agent in sim.agents:
        def planar_update(*args, _orig=agent.planar.update, **kw):
            out = _orig(*args, **kw)
            planned.append((np.array(args[3]), out.moves.copy()))
            return out

        def altitude_update(*args, _orig=agent.altitude.update, **kw):
            out = _orig(*args, **kw)
            thrusts.append((args[4], out.moves.copy()))
            return out

        agent.planar.update = planar_update
        agent.altitude.update = altitude_update
    res = sim.run()
    pm, am = sc.planar_mpc, sc.altitude_mpc
    hc = pm.control_horizon
    tol = 1e-9

    # applied inputs, as recorded
    assert np.all(np.abs(res.virtual) <= pm.input_bound + tol)
    assert np.all(np.abs(res.thrust) <= am.thrust_bound + tol)
    virtual = np.concatenate((np.zeros((1, res.n_agents, 2)), res.virtual))  # u(-1) = 0
    assert np.all(np.abs(np.diff(virtual, axis=0)) <= pm.delta_bound + tol)
    thrust = np.concatenate((np.full((1, res.n_agents), TABLE_I.hover_thrust), res.thrust))
    assert np.all(np.abs(np.diff(thrust, axis=0)) <= am.delta_bound + tol)
    # the run pressed against the bounds, so the check above is not vacuous
    assert np.max(np.abs(np.diff(virtual, axis=0))) > pm.delta_bound - 1e-6
    assert np.max(np.abs(res.virtual)) > pm.input_bound - 1e-6

    # every planned move sequence (10e-10f, 18i-18l)
    assert len(planned) == res.t.size * res.n_agents
    for u_prev, moves in planned:
        for a in range(2):
            mv = moves[a * hc : (a + 1) * hc]
            assert np.all(np.abs(mv) <= pm.delta_bound + tol)
            assert np.all(np.abs(u_prev[a] + np.cumsum(mv)) <= pm.input_bound + 1e-8)
    for f_prev, moves in thrusts:
        assert np.all(np.abs(moves) <= am.delta_bound + tol)
        assert np.all(np.abs(f_prev + np.cumsum(moves)) <= am.thrust_bound + 1e-8)
    # and every QP the planar MPC posed encodes Table IV
    for rec in recorders:
        for qp, sol in rec.calls:
            np.testing.assert_array_equal(qp.lb[: 2 * hc], -pm.delta_bound)
            np.testing.assert_array_equal(qp.ub[: 2 * hc], pm.delta_bound)
            if sol.status is QPStatus.OPTIMAL:
                assert qp.violation(sol.x) < 1e-8
    # recorded set-points follow the applied virtual controls through (11)-(13), psi_d = 0
    for k in range(0, res.t.size, 7):
        for i in range(res.n_agents):
            phi, theta = attitude_setpoint(*res.virtual[k, i], res.states[k, i, S.PSI])
            np.testing.assert_allclose(res.setpoint[k, i, :2], [phi, theta], atol=1e-12)
            assert res.setpoint[k, i, 2] == 0.0


# =============================================================================================
# set-points, eqs. (11)-(13)
# =============================================================================================
def test_attitude_setpoint_inverts_11ab():
    rng = np.random.default_rng(8)
    for _ in range(500):
        u_x, u_y = rng.uniform(-0.5, 0.5, 2)
        psi = rng.uniform(-np.pi, np.pi)
        phi, theta = attitude_setpoint(u_x, u_y, psi)
        assert abs(phi) < np.pi / 2 and abs(theta) < np.pi / 2
        cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
        assert cf * cp * st + sf * sp == pytest.approx(u_x, abs=1e-12)  # (11a)
        assert cf * sp * st - cp * sf == pytest.approx(u_y, abs=1e-12)  # (11b)
        # (11a-b) are the horizontal components of R e_z: the thrust points where the MPC asked
        R = rotation_matrices(np.array(phi), np.array(theta), np.array(psi))
        np.testing.assert_allclose(R[:2, 2], [u_x, u_y], atol=1e-12)


def test_attitude_setpoint_at_zero_yaw_is_12_and_corrected_13():
    rng = np.random.default_rng(9)
    for _ in range(100):
        u_x, u_y = rng.uniform(-0.2, 0.2, 2)
        phi, theta = attitude_setpoint(u_x, u_y, 0.0)
        assert phi == pytest.approx(-np.arcsin(u_y), abs=1e-14)  # the printed (13) has the wrong sign: +y must move +y
        assert theta == pytest.approx(np.arcsin(u_x / np.cos(phi)), abs=1e-14)  # (12)
    assert attitude_setpoint(0.0, 0.0, 1.0) == pytest.approx((0.0, 0.0), abs=1e-15)


# =============================================================================================
# closed-loop signs: a single agent moves towards a reference 1 m away
# =============================================================================================
@pytest.mark.parametrize(
    "offset,axis",
    [((1.0, 0.0, 0.0), 0), ((0.0, 1.0, 0.0), 1), ((0.0, 0.0, -1.0), 2), ((-1.0, 0.0, 0.0), 0)],
    ids=["+x", "+y", "up(-z)", "-x"],
)
def test_single_agent_moves_towards_the_reference(offset, axis):
    sc = loads_scenario(single_agent(offset))
    res = swarmpc.Simulation(sc).run()
    pos = res.positions[:, 0]
    target = offset[axis]
    final = pos[-1, axis]
    assert np.sign(final) == np.sign(target)
    assert abs(final) > 0.6, f"moved only {final:.3f} m of {target} m in 3 s"
    assert abs(final - target) < 0.4
    # it went the right way all along, and did not overshoot wildly
    assert np.all(np.sign(target) * pos[:, axis] > -0.02)
    assert np.max(np.sign(target) * pos[:, axis]) < 1.3
    others = [a for a in range(3) if a != axis]
    assert np.max(np.abs(pos[:, others])) < 0.05
    # first commands have the physically right sign
    if axis == 0:  # x'' = -f/m c_phi s_theta: nose down (theta < 0) flies +x
        assert np.sign(res.setpoint[1, 0, 1]) == -np.sign(target)
        assert np.sign(res.virtual[0, 0, 0]) == -np.sign(target)
    elif axis == 1:  # y'' = f/m s_phi at psi = 0: roll right (phi > 0) flies +y
        assert res.setpoint[1, 0, 0] > 0 and res.virtual[0, 0, 1] < 0
    else:  # NED: climbing needs more than hover thrust
        assert res.thrust[0, 0] > TABLE_I.hover_thrust


def test_single_agent_moves_towards_the_reference_with_slsqp():
    sc = loads_scenario(single_agent((1.0, 0.0, 0.0), duration=2.0) + 'solver = "slsqp"\n')
    res = swarmpc.Simulation(sc).run()
    assert res.positions[-1, 0, 0] > 0.5
