"""Fly a swarmpc scenario on RotorPy's Multirotor: swarmpc's controllers on another simulator's plant.

    python examples/rotorpy_swarm.py SCENARIO [--motor-lag S] [--attitude pid|rotorpy] [--out DIR]

SCENARIO is a built-in name (``swarmpc list``) or a scenario file. Each agent is one RotorPy
``Multirotor`` (rotor speeds with a first-order motor lag, rotor drag, induced inflow, translational
lift and frame drag, integrated by SciPy's RK45), driven by a :class:`swarmpc.Controller` per agent
that only talks to the others through a :class:`swarmpc.InProcessTransport`. RotorPy works in a z-up
world with a forward-left-up body; the controllers see the vehicles through
:meth:`swarmpc.Observation.from_zup` and their torques go back through D = diag(1, -1, -1).

The whole scenario is flown: its obstacles (sensed through :class:`swarmpc.World`), its
``[communication]`` links (:class:`swarmpc.LinkModelTransport`), its ``[[failures]]``
(:meth:`swarmpc.Controller.fail`) and its ``[wind]``, given to RotorPy as the air's velocity at each
vehicle, so that RotorPy's own rotor and frame drag act on the airspeed (the table's linear
``drag`` coefficient belongs to swarmpc's plant and is not used).

Prints ONE JSON object on stdout: the paper's Table V figures (MSE per axis, mean distance per
agent), the minimum separation (against 2 r_ag) and obstacle clearance, and how the run was flown.
``--out DIR`` writes a run folder as ``swarmpc run`` does (scenario.toml, trajectory.csv,
metrics.json, extras.npz, figures; ``swarmpc view DIR`` opens it). Exit status: 0 safe, 1 a
separation or obstacle violation, or a vehicle that lost control (tilted past 80 deg: the run
stops there, and the JSON and the folder hold the steps before, with ``lost_control`` saying
what happened), 2 bad input.

The vehicle: swarmpc's rigid body on the Hummingbird's propellers
------------------------------------------------------------------
* Mass, inertia and arm length are the scenario's ``[vehicle]`` table (Table I: 1.0 kg,
  (8e-3, 8e-3, 14.2e-3) kg m^2, 0.24 m). The four rotors sit at the arm length on the diagonals
  (an X frame, as RotorPy's Hummingbird), so the PID's torques are produced by differential rotor
  thrust with a lever of l / sqrt(2) = 0.17 m about x and y.
* Propeller and aerodynamic coefficients are RotorPy's identified Hummingbird set (thrust
  k_eta = 5.57e-6 N/(rad/s)^2, yaw moment k_m = 1.36e-7 N m/(rad/s)^2, rotor drag k_d, induced
  inflow k_z, translational lift k_h, frame drag c_D): the one complete, consistent set RotorPy
  ships; scaling single coefficients would invent numbers. At 1 kg they hover at 664 rad/s
  (6,300 rpm), well inside the Hummingbird's 0-1500 rad/s, and their rotor drag comes to
  ~0.32 N per m/s of airspeed at hover (~0.8 N at 2.5 m/s), which swarmpc's models do not know.
* Rotor speeds are bounded so that the four rotors together give 1.25 x the altitude MPC's thrust
  bound (20 N -> 25 N, 1059 rad/s): the MPC may command the full 20 N and the rotors keep a margin
  for the attitude torques (with no margin, every rotor is pinned at full speed whenever the climb
  asks for 20 N, and the vehicle has no roll or pitch authority left). The floor is 0 rad/s: rotors
  do not push down.
* The motor time constant (rotor speed, first order) is ``--motor-lag``, default 0.02 s. RotorPy's
  Hummingbird has 0.005 s; the larger motors and propellers of a 1 kg vehicle respond more slowly,
  so the example is checked at 0.02 s and 0.04 s. The rotors start at hover speed.

The attitude loop
-----------------
``--attitude pid`` (default): swarmpc's attitude PID (eq. 19, :meth:`swarmpc.Controller.torque`)
at the scenario's inner rate (250 Hz), sent as collective thrust and body moments (RotorPy's
``cmd_ctbm``). Its gains (natural frequency 30 rad/s, damping 0.9) assume torques that act at once.
A motor lag tau adds a pole at 1/tau: with the PID's four closed-loop poles, the least damped pair
has damping 0.31 at tau = 0.02 s but 0.09 at tau = 0.04 s, where Case 1 loses control at 6.5 s.
So the gains are scaled in frequency (K_P s^2, K_I s^3, K_D s: the same design at s times the
bandwidth) by the largest s <= 1 that keeps every axis' damping >= 0.3 with the motor lag: s = 1
(the scenario's gains, unchanged) up to 0.02 s, s = 0.83 at 0.025 s, 0.52 (15.6 rad/s) at 0.04 s,
0.21 at 0.1 s. The gains flown are in the run folder's scenario.toml, and the scale in the JSON.

``--attitude rotorpy``: the commands' attitude level instead (:meth:`swarmpc.Command.to_zup`,
thrust and attitude quaternion) flown by RotorPy's own geometric attitude controller
(``cmd_ctatt``, its Hummingbird gains kp_att 544, kd_att 46.64 per unit inertia) at the same rate.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np

#: z-up world / FLU body <-> NED world / FRD body, on both frames (its own inverse)
FLIP = np.array([1.0, -1.0, -1.0])
#: rotor speeds are bounded so that 4 rotors give this times the altitude MPC's thrust bound
THRUST_HEADROOM = 1.25
#: the least closed-loop damping kept when the PID's gains are scaled for the motor lag
MIN_DAMPING = 0.3
#: --motor-lag's accepted range, s
MOTOR_LAG_RANGE = (1e-3, 0.1)
#: a vehicle tilted beyond this (rad) has lost control: the run stops there
LOST_TILT = np.radians(80.0)


class UsageError(Exception):
    """Bad input: exit 2 with this one-line message."""


class LostControl(Exception):
    """A vehicle left controlled flight (non-finite state or tilt past LOST_TILT)."""


# -- the vehicle ---------------------------------------------------------------------------------
def quad_params(vehicle, motor_lag: float, thrust_bound: float) -> dict:
    """RotorPy ``quad_params`` of a swarmpc ``[vehicle]`` table on the Hummingbird's propellers
    (see the module docstring)."""
    from rotorpy.vehicles.hummingbird_params import quad_params as hummingbird

    params = copy.deepcopy(hummingbird)
    ixx, iyy, izz = (float(v) for v in vehicle.inertia)
    params.update(mass=float(vehicle.mass), Ixx=ixx, Iyy=iyy, Izz=izz, Ixy=0.0, Iyz=0.0, Ixz=0.0)
    arm, diag = float(vehicle.arm_length), np.sqrt(0.5)
    # X frame, rotors 1-4 front-left, front-right (z-up body: y is left), rear-right, rear-left, as the Hummingbird's
    params["rotor_pos"] = {f"r{i + 1}": arm * np.array([sx * diag, sy * diag, 0.0])
                           for i, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, -1), (-1, 1)))}
    params["tau_m"] = float(motor_lag)
    params["rotor_speed_min"] = 0.0
    params["rotor_speed_max"] = float(np.sqrt(THRUST_HEADROOM * thrust_bound / (4.0 * params["k_eta"])))
    params["motor_noise_std"] = 0.0
    return params


class RotorPyFleet:
    """N RotorPy ``Multirotor`` vehicles (one per agent), each with its own RotorPy state dict."""

    def __init__(self, params: dict, starts_ned: np.ndarray, gravity: float, abstraction: str) -> None:
        from rotorpy.vehicles.multirotor import Multirotor

        hover = np.sqrt(params["mass"] * gravity / (4.0 * params["k_eta"]))
        self.abstraction = abstraction
        self.vehicles, self.states = [], []
        for start in np.asarray(starts_ned, dtype=float):
            state = {"x": FLIP * start, "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3),
                     "wind": np.zeros(3), "rotor_speeds": np.full(4, hover)}
            vehicle = Multirotor(params, initial_state=copy.deepcopy(state), control_abstraction=abstraction)
            vehicle.g = gravity  # RotorPy's default is 9.81 too; a scenario may set another
            vehicle.weight = np.array([0.0, 0.0, -params["mass"] * gravity])
            self.vehicles.append(vehicle)
            self.states.append(state)

    def observe(self, i: int, step: int = 0, time_s: float = 0.0):
        """Agent i's vehicle as swarmpc sees it: an Observation (NED/FRD 12-state) from RotorPy's
        z-up position, world velocity, quaternion and FLU body rates."""
        import swarmpc

        s = self.states[i]
        return swarmpc.Observation.from_zup(step, time_s, s["x"], s["v"], quaternion=s["q"], body_rates=s["w"])

    def states_ned(self) -> np.ndarray:
        """(N, 12) swarmpc states of all vehicles."""
        return np.array([self.observe(i).state for i in range(len(self.states))])

    def set_wind(self, wind_ned: np.ndarray) -> None:
        """The air's velocity at each vehicle (N, 3) m/s, NED, held until set again: RotorPy's
        aerodynamics (rotor and frame drag) act on the airspeed."""
        for state, wind in zip(self.states, np.asarray(wind_ned, dtype=float)):
            state["wind"] = FLIP * wind

    def step_moments(self, i: int, thrust: float, torque_frd: np.ndarray, dt: float) -> None:
        """Collective thrust (N, along the body's up axis) and FRD body torques (N m), held for dt."""
        control = {"cmd_thrust": float(thrust), "cmd_moment": FLIP * np.asarray(torque_frd, dtype=float)}
        self.states[i] = self.vehicles[i].step(self.states[i], control, dt)

    def step_attitude(self, i: int, thrust: float, quaternion_zup: np.ndarray, dt: float) -> None:
        """Collective thrust (N) and an attitude set-point (z-up body-to-world quaternion x y z w)."""
        control = {"cmd_thrust": float(thrust), "cmd_q": np.asarray(quaternion_zup, dtype=float)}
        self.states[i] = self.vehicles[i].step(self.states[i], control, dt)


# -- the attitude PID's gains for a lagging motor ------------------------------------------------
def least_damping(kp, ki, kd, inertia, motor_lag: float) -> float:
    """The least damping ratio over axes of the PID loop I s^2 theta = T (eq. 19, derivative on the
    measured rate) with torques behind a first-order lag tau: the roots of
    I tau s^4 + I s^3 + K_D s^2 + K_P s + K_I."""
    worst = np.inf
    for i, p, n, d in zip(inertia, kp, ki, kd):
        roots = np.roots([i * motor_lag, i, d, p, n])
        if np.any(roots.real >= 0):
            return -np.inf
        worst = min(worst, float(np.min(-roots.real / np.abs(roots))))
    return worst


def pid_gain_scale(attitude, inertia, motor_lag: float) -> float:
    """The largest s in (0, 1] (to 1e-3) for which the gains (K_P s^2, K_I s^3, K_D s) keep
    every axis' closed-loop damping >= MIN_DAMPING with the motor lag (1 if the scenario's do)."""
    def damping(s: float) -> float:
        return least_damping(np.multiply(attitude.kp, s * s), np.multiply(attitude.ki, s ** 3),
                             np.multiply(attitude.kd, s), inertia, motor_lag)

    if damping(1.0) >= MIN_DAMPING:
        return 1.0
    lo, hi = 0.05, 1.0  # damping grows as the bandwidth drops below 1/tau
    if damping(lo) < MIN_DAMPING:
        return lo
    while hi - lo > 1e-3:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if damping(mid) >= MIN_DAMPING else (lo, mid)
    return round(lo, 3)


def with_scaled_pid(scenario, scale: float):
    """The scenario with its attitude gains scaled in frequency by ``scale``."""
    if scale == 1.0:
        return scenario
    from swarmpc.scenario import parse_scenario

    data = scenario.model_dump(mode="json")
    a = scenario.attitude
    data["attitude"].update(kp=[g * scale ** 2 for g in a.kp], ki=[g * scale ** 3 for g in a.ki],
                            kd=[g * scale for g in a.kd])
    return parse_scenario(data, "rotorpy_swarm")


# -- the closed loop -----------------------------------------------------------------------------
def fly(scenario, motor_lag: float = 0.02, attitude: str = "pid"):
    """Fly ``scenario`` on RotorPy. Returns (result, facts): the SimulationResult (with metrics)
    and a dict of how it was flown. If a vehicle leaves controlled flight the run stops there: the
    result holds the steps before, and ``facts["lost_control"]`` says what happened."""
    import swarmpc

    scale = None  # the PID's gain scale (None: RotorPy's attitude controller flies)
    if attitude == "pid":
        scale = pid_gain_scale(scenario.attitude, scenario.vehicle.inertia, motor_lag)
        scenario = with_scaled_pid(scenario, scale)
    n = len(scenario.agents)
    params = quad_params(scenario.vehicle, motor_lag, scenario.altitude_mpc.thrust_bound)
    starts = np.array([a.start for a in scenario.agents], dtype=float)
    fleet = RotorPyFleet(params, starts, scenario.vehicle.gravity, "cmd_ctbm" if attitude == "pid" else "cmd_ctatt")

    # ideal links, or the scenario's [communication] link model (range, delay, loss)
    transport = (swarmpc.InProcessTransport(n) if scenario.communication is None
                 else swarmpc.LinkModelTransport(n, scenario.communication))
    failures = {f.agent: f.time for f in scenario.failures}  # [[failures]]: silent from then on, holding
    ctrls = [swarmpc.Controller(scenario, i, transport) for i in range(n)]
    for i, c in enumerate(ctrls):
        c.start(fleet.observe(i).state)
    transport.end_step()
    world, recorder = swarmpc.World(scenario), swarmpc.Recorder(scenario)
    t0 = time.perf_counter()
    try:
        _loop(scenario, fleet, ctrls, transport, world, recorder, attitude, failures)
        lost = None
    except LostControl as exc:
        if recorder.steps == 0:
            raise
        lost = str(exc)
    result = recorder.result(time.perf_counter() - t0)
    facts = {"motor_lag_s": motor_lag, "attitude": attitude, "pid_gain_scale": scale,
             "rotor_speed_max_rad_s": round(params["rotor_speed_max"], 1), "lost_control": lost}
    return result, facts


def _loop(scenario, fleet, ctrls, transport, world, recorder, attitude, failures) -> None:
    """Control steps k = 0..K: observe, step the controllers, record, then fly the inner loop."""
    n, dt_in, sub = len(ctrls), ctrls[0].inner_dt, ctrls[0].rate_multiple
    for k in range(scenario.steps + 1):
        t = k * scenario.dt
        own = [fleet.observe(i, k, t) for i in range(n)]
        states = np.array([o.state for o in own])
        _check(states, k)
        for i in [i for i, when in failures.items() if when <= t + 1e-9]:
            ctrls[i].fail(states[i])
            del failures[i]
        sensed, masks = world.observations(k, states)  # what the sensors report (NED), for the states RotorPy gives
        observations = [o.with_sensing(s.obstacles, s.neighbours) for o, s in zip(own, sensed)]
        commands = [c.step(o) for c, o in zip(ctrls, observations)]
        transport.end_step()
        recorder.record(k, states, commands, masks if masks.size else None)
        if k == scenario.steps:
            break
        wind = world.wind_at(k, states[:, 0:3], np.array([o.velocity for o in own]))
        if wind is not None:  # [wind]: RotorPy's aerodynamics take it in place of swarmpc's linear drag
            fleet.set_wind(wind)
        if attitude == "pid":
            for _ in range(sub):
                for i, c in enumerate(ctrls):
                    torque = c.torque(fleet.observe(i).state, dt_in)
                    fleet.step_moments(i, commands[i].thrust, torque, dt_in)
        else:
            targets = [cmd.to_zup() for cmd in commands]
            for _ in range(sub):
                for i, (thrust, quaternion) in enumerate(targets):
                    fleet.step_attitude(i, thrust, quaternion, dt_in)


def _check(states: np.ndarray, k: int) -> None:
    if not np.all(np.isfinite(states)):
        raise LostControl(f"a vehicle's state became non-finite at step {k}")
    tilt = np.arccos(np.clip(np.cos(states[:, 3]) * np.cos(states[:, 4]), -1.0, 1.0))
    if np.any(tilt > LOST_TILT):
        i = int(np.argmax(tilt))
        raise LostControl(f"agent {i} tilted {np.degrees(tilt[i]):.0f} deg at step {k}: it lost control")


def summary(result, facts: dict, out: Path | None) -> dict:
    """The printed JSON: Table V's figures, safety, and how the run was flown."""
    m = result.metrics
    need = 2.0 * result.scenario.vehicle.radius
    sep, clear = m["min_separation"], m["min_obstacle_clearance"]
    safe = facts["lost_control"] is None and (sep is None or sep >= need) and (clear is None or clear >= 0.0)
    return {
        "scenario": result.scenario.name, "plant": "rotorpy.Multirotor", **facts,
        "mse": m["mse"], "mean_distance": m["mean_distance"],
        "min_separation": sep, "required_separation": need, "min_obstacle_clearance": clear,
        "collisions": m["collisions"], "obstacle_violations": m["obstacle_violations"],
        "max_tilt_deg": m["max_tilt_deg"], "safe": bool(safe), "wall_time_s": round(m["wall_time_s"], 2),
        "out": None if out is None else str(out),
    }


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2
        raise UsageError(message)


def _parse(argv) -> argparse.Namespace:
    p = _Parser(description=__doc__.splitlines()[0])
    p.add_argument("scenario", help="a built-in scenario name (swarmpc list) or a scenario .toml file")
    p.add_argument("--motor-lag", type=float, default=0.02, metavar="S",
                   help="motor time constant, s (default 0.02)")
    p.add_argument("--attitude", choices=("pid", "rotorpy"), default="pid",
                   help="attitude loop: swarmpc's PID torques (default) or RotorPy's attitude controller")
    p.add_argument("--out", metavar="DIR", help="write a run folder (scenario, trajectory, metrics, figures) here")
    return p.parse_args(argv)


def main(argv=None) -> int:
    try:
        args = _parse(argv)
        lo, hi = MOTOR_LAG_RANGE
        if not (np.isfinite(args.motor_lag) and lo <= args.motor_lag <= hi):
            raise UsageError(f"--motor-lag {args.motor_lag}: expected a motor time constant in [{lo}, {hi}] s")
        out = Path(args.out) if args.out else None
        if out is not None and out.exists() and not out.is_dir():
            raise UsageError(f"--out {out}: exists and is not a folder; expected a folder path")
        try:
            import rotorpy  # noqa: F401
        except ImportError:
            raise UsageError("RotorPy is not installed: pip install 'swarmpc[rotorpy]'") from None
        from swarmpc import ScenarioError, load_scenario

        try:
            scenario = load_scenario(args.scenario)
        except ScenarioError as exc:
            raise UsageError(str(exc).splitlines()[0]) from None
    except UsageError as exc:
        print(f"rotorpy_swarm.py: error: {exc}", file=sys.stderr)
        return 2
    result, facts = fly(scenario, args.motor_lag, args.attitude)
    if facts["lost_control"]:
        print(f"rotorpy_swarm.py: {facts['lost_control']}", file=sys.stderr)
    if out is not None:
        result.save(out)
        result.plot(out)
    report = summary(result, facts, out)
    print(json.dumps(report))
    return 0 if report["safe"] else 1


if __name__ == "__main__":
    sys.exit(main())
