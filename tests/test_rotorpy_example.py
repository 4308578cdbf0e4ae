"""examples/rotorpy_swarm.py: swarmpc's controllers fly RotorPy's Multirotor (the optional
``rotorpy`` extra, which ``make test`` installs). Case 2 end to end as a subprocess, its safety
recomputed from the written trajectory.csv with plain NumPy; the frame conversions and the gain
scaling on their own."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "rotorpy_swarm.py"


def _example():
    spec = importlib.util.spec_from_file_location("rotorpy_swarm", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run(*args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXAMPLE), *args], capture_output=True, text=True, timeout=timeout,
                          cwd=ROOT)


@pytest.mark.slow
def test_case2_on_rotorpy_is_safe_from_the_written_trajectory(tmp_path):
    out = tmp_path / "run"
    proc = _run("case2", "--motor-lag", "0.02", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1, proc.stdout  # ONE JSON object
    report = json.loads(lines[0])
    for name in ("scenario.toml", "trajectory.csv", "metrics.json", "extras.npz"):
        assert (out / name).is_file(), name
    assert list(out.glob("*.png")), "figures"

    scenario = tomllib.loads((out / "scenario.toml").read_text())
    radius = scenario["vehicle"]["radius"]
    header = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    table = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    n = int(table[:, header.index("agent")].max()) + 1
    assert n == len(scenario["agents"]) == 3
    x = header.index("x")
    pos = table[:, x:x + 3].reshape(-1, n, 3)
    t = table[::n, header.index("t")]
    assert pos.shape[0] == 501 and np.all(np.isfinite(pos))

    gaps = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=-1)
    gaps[:, np.arange(n), np.arange(n)] = np.inf
    assert gaps.min() >= 2 * radius
    clearance = np.inf
    for obs in scenario["obstacles"]:
        centre = np.asarray(obs["center"]) + np.outer(t, obs.get("velocity", [0.0, 0.0, 0.0]))
        clearance = min(clearance, (np.linalg.norm(pos - centre[:, None, :], axis=-1) - obs["radius"] - radius).min())
    assert clearance >= 0.0

    assert report["min_separation"] == pytest.approx(gaps.min(), abs=1e-6)
    assert report["min_obstacle_clearance"] == pytest.approx(clearance, abs=1e-6)
    assert report["safe"] is True and report["required_separation"] == pytest.approx(2 * radius)
    assert report["plant"] == "rotorpy.Multirotor" and report["pid_gain_scale"] == 1.0
    # the agents do reach the line they share: Table V's order of magnitude (swarmpc's own plant: ~0.4)
    assert max(report["mse"].values()) < 1.5 and max(report["mean_distance"]) < 1.5


def test_frames_signs_on_the_rotorpy_vehicle():
    """Positive FRD torques raise roll, pitch and yaw as swarmpc's NED state reads them, and a
    vehicle rolled right (phi > 0) accelerates east (+y NED); hover holds still."""
    ex = _example()
    import swarmpc

    sc = swarmpc.load_scenario("hover")
    params = ex.quad_params(sc.vehicle, 0.02, sc.altitude_mpc.thrust_bound)
    start = np.array([[1.0, 2.0, -3.0]])
    hover = sc.vehicle.mass * sc.vehicle.gravity

    fleet = ex.RotorPyFleet(params, start, sc.vehicle.gravity, "cmd_ctbm")
    np.testing.assert_allclose(fleet.states_ned()[0, 0:3], start[0])
    for _ in range(25):
        fleet.step_moments(0, hover, np.zeros(3), 0.004)
    np.testing.assert_allclose(fleet.states_ned()[0], np.r_[start[0], np.zeros(9)], atol=1e-9)

    for axis in range(3):
        fleet = ex.RotorPyFleet(params, start, sc.vehicle.gravity, "cmd_ctbm")
        torque = np.zeros(3)
        torque[axis] = 0.02
        for _ in range(25):
            fleet.step_moments(0, hover, torque, 0.004)
        state = fleet.states_ned()[0]
        assert state[3 + axis] > 1e-3 and state[9 + axis] > 1e-2, (axis, state)
        others = [a for a in range(3) if a != axis]
        assert np.all(np.abs(state[3 + np.array(others)]) < 1e-3 * state[3 + axis] + 1e-9)

    fleet = ex.RotorPyFleet(params, start, sc.vehicle.gravity, "cmd_ctatt")
    thrust, quaternion = _command(setpoint=(np.radians(5.0), 0.0, 0.0), thrust=hover / np.cos(np.radians(5.0)))
    for _ in range(150):
        fleet.step_attitude(0, thrust, quaternion, 0.004)
    state = fleet.states_ned()[0]
    assert state[3] == pytest.approx(np.radians(5.0), abs=np.radians(0.5))
    assert state[1] - start[0, 1] > 0.05  # moved east
    assert abs(state[0] - start[0, 0]) < 0.02


def _command(setpoint, thrust):
    """A Command's z-up form for a set-point, through the public Command.to_zup."""
    import swarmpc

    fields = dict.fromkeys(swarmpc.Command.__dataclass_fields__)
    fields.update(thrust=thrust, setpoint=np.asarray(setpoint, dtype=float), virtual=np.zeros(2),
                  plan=np.zeros((2, 3)), n_agent_rows=0, n_obstacle_rows=0, plan_steps={})
    return swarmpc.Command(**fields).to_zup()


def test_pid_gains_are_kept_for_fast_motors_and_slowed_for_slow_ones():
    ex = _example()
    import swarmpc

    sc = swarmpc.load_scenario("case1")
    a, inertia = sc.attitude, sc.vehicle.inertia
    assert ex.least_damping(a.kp, a.ki, a.kd, inertia, 0.02) == pytest.approx(0.315, abs=0.01)
    assert ex.least_damping(a.kp, a.ki, a.kd, inertia, 0.04) == pytest.approx(0.093, abs=0.01)
    assert ex.pid_gain_scale(a, inertia, 0.005) == 1.0
    assert ex.pid_gain_scale(a, inertia, 0.02) == 1.0
    scale = ex.pid_gain_scale(a, inertia, 0.04)
    assert 0.45 <= scale <= 0.55
    slowed = ex.with_scaled_pid(sc, scale).attitude
    assert ex.least_damping(slowed.kp, slowed.ki, slowed.kd, inertia, 0.04) >= ex.MIN_DAMPING
    np.testing.assert_allclose(slowed.kp, np.multiply(a.kp, scale ** 2))


@pytest.mark.parametrize("args, words", [
    (("no-such-scenario",), "no-such-scenario"),
    (("case2", "--motor-lag", "0"), "--motor-lag"),
    (("case2", "--attitude", "nope"), "--attitude"),
])
def test_bad_input_exits_2_with_one_line(args, words):
    proc = _run(*args, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    assert len(proc.stderr.strip().splitlines()) == 1 and words in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_a_vehicle_that_loses_control_stops_the_run_with_exit_1(tmp_path):
    """RotorPy's attitude controller behind 0.1 s motors is unstable (a closed-loop pair at
    +0.65 rad/s): the run stops when a vehicle tilts past 80 deg, and still reports and writes."""
    from swarmpc import load_scenario
    from swarmpc.scenario import parse_scenario, scenario_to_toml

    data = load_scenario("case1").model_dump(mode="json")  # the climb: the vehicle tips within 2 s
    data["duration"] = 3.0
    path = tmp_path / "short.toml"
    path.write_text(scenario_to_toml(parse_scenario(data, "test")))
    proc = _run(str(path), "--attitude", "rotorpy", "--motor-lag", "0.1", "--out", str(tmp_path / "run"))
    assert proc.returncode == 1, proc.stderr
    report = json.loads(proc.stdout)
    assert report["safe"] is False and "lost control" in report["lost_control"]
    assert report["pid_gain_scale"] is None
    assert "lost control" in proc.stderr and "Traceback" not in proc.stderr
    assert (tmp_path / "run" / "trajectory.csv").is_file()
