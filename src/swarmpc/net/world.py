"""The world process: the plant, the attitude inner loop, the clock, sensing and the record; the
agents' controllers run in other processes and answer over the network (:mod:`.link`).

:class:`NetworkFleet` stands where the simulator's :class:`~swarmpc.hosts.Fleet` stands: each
step it sends the vehicles' states (and, in lock-step, each agent's inbox as plan keys, as to a
worker process) and gathers the agents' commands.

* **Lock-step**: the world waits for every agent's command, so the run is the same as in one
  process, byte for byte.
* **Real time**: step k is sent at wall-clock time start + k Ts; a command that has not come
  within ``deadline`` x Ts is a deadline miss and the agent's last command is held. The agents
  use the plans that have reached them.
* **An agent lost** (its process ended or was killed: its liveliness token went) is failed as
  ``[[failures]]`` fails an agent: from that step a controller in the world holds it where it is,
  silent. The others are told: they stop using its last plan (which no longer says where it
  goes: it brakes to hold) and avoid it as a vehicle their sensors report.
"""

from __future__ import annotations

import time

import numpy as np

from ..control.agent import AgentCommand
from ..control.altitude import Fallback, MPCOutcome
from ..control.qp import QPStatus
from ..hosts import AgentInput, Snapshot, _Block
from ..scenario import Scenario
from . import codec
from .link import WorldLink

#: a lock-step world gives up on an agent that is present but silent for this long (s)
STEP_TIMEOUT = 120.0
#: real time: a command must come within this fraction of Ts after its step was sent
DEADLINE = 0.8


class NetworkFleet:
    """The scenario's N controllers, each in its own process behind ``link``."""

    def __init__(self, link: WorldLink, scenario: Scenario, vehicle, solver: str, realtime: bool = False,
                 deadline: float = DEADLINE) -> None:
        self.link, self.scenario, self.vehicle, self.solver = link, scenario, vehicle, solver
        self.n = n = len(scenario.agents)
        self.realtime, self.deadline = realtime, deadline
        self.local: list = []  # no controller runs in the world (but the stand-ins of lost agents)
        self.workers = n
        self.failed = [False] * n
        self.misses = [0] * n  # real time: steps whose command came late or not at all
        self.lost: dict[int, dict] = {}  # agent -> {"agent", "step", "time"}
        self._standins: dict[int, _Block] = {}
        self._last: list[AgentCommand | None] = [None] * n
        self.arrivals: list[tuple[int, int, int, int, float]] = []  # (receiver, sender, step, reported at, delay s)
        self.published: list[set[int]] = [set() for _ in range(n)]  # steps of each agent's plans
        self.world_late = 0  # real time: steps the world itself sent late (more than Ts behind)
        self.command_wait: list[float] = []  # s from sending step k to the last command in
        self._entered: list[float] = []  # monotonic time at each step's start (the swarm step's period)
        self._start: float | None = None

    def handshake(self, states) -> list:
        """Every agent announces its start (its plan before step 0)."""
        n = self.n
        self.link.open_step(-1)
        self.link.send_step(codec.StepMessage(-1, -self.scenario.dt, np.asarray(states, float),
                                              np.zeros((n, 3)), np.zeros(n, bool), np.zeros(n, bool), None, None))
        got = self.link.collect(-1, None, STEP_TIMEOUT)
        missing = [i for i in range(n) if i not in got]
        if missing:
            from .zenoh_transport import NetworkError

            raise NetworkError(f"agents {missing} left before the run started")
        return [codec.decode_plan(got[i])[0] for i in range(n)]

    def step(self, inputs: list[AgentInput], published, keep_from: int | None, snapshot: Snapshot) -> list:
        k, n, dt = snapshot.step, self.n, self.scenario.dt
        self._entered.append(time.monotonic())
        deadline = None
        if self.realtime:
            now = time.monotonic()
            if self._start is None:
                self._start = now
            tick = self._start + k * dt
            if now < tick:
                time.sleep(tick - now)
            elif now > tick + dt:
                self.world_late += 1
            deadline = max(tick, time.monotonic()) + self.deadline * dt
        self._mark_lost(k, snapshot.time)
        lost = self._standins  # their plans no longer say where they go: the others stop using them
        inboxes = None if self.realtime else tuple(
            tuple(key for key in item.for_worker().inbox if key[0] not in lost) for item in inputs)
        fail = np.array([item.fail for item in inputs], dtype=bool)
        lost_mask = np.array([i in lost for i in range(n)], dtype=bool)
        self.link.open_step(k)
        sent = time.monotonic()
        self.link.send_step(codec.StepMessage(k, snapshot.time, snapshot.states, snapshot.velocities, fail,
                                              lost_mask, inboxes, keep_from))
        got = self.link.collect(k, deadline, STEP_TIMEOUT)
        self.command_wait.append(time.monotonic() - sent)
        self._mark_lost(k, snapshot.time, got)
        out = []
        for item in inputs:
            i = item.agent
            if i in self._standins:
                cmd, msg = self._standins[i].step([AgentInput(i, None, (), not self.failed[i])], snapshot)[0]
            elif i in got:
                answer = codec.decode_command(got[i])
                cmd, msg = answer.command, answer.message
                self._account(answer, k)
            else:  # real time: no command in time
                self.misses[i] += 1
                cmd, msg = self._held(i, snapshot), None
            self._last[i] = cmd
            if i in self._standins or i in got:
                self.failed[i] = msg is None
            out.append((cmd, msg))
        for data in self.link.take_late():  # late commands: not applied, but what they say about the network counts
            try:
                self._account(codec.decode_command(data), None)
            except codec.WireError:
                pass
        return out

    def _account(self, answer: codec.CommandMessage, k: int | None) -> None:
        if answer.message is not None:
            self.published[answer.agent].add(answer.step)
        at = answer.step if k is None else k
        for (sender, step), delay in zip(answer.received.tolist(), answer.delays.tolist()):
            self.arrivals.append((answer.agent, sender, step, at, delay))

    def _mark_lost(self, k: int, t: float, answered=()) -> None:
        """Agents whose process went: a stand-in fails them from this step (or the next, if their
        command for this one came)."""
        for i in self.link.lost_now():
            if i in self._standins or (i in answered and i not in self.lost):
                continue
            block = _Block(self.scenario, self.vehicle, self.solver, range(i, i + 1))
            agent, last = block.agents[i], self._last[i]
            if last is not None:  # carry on from its last command
                agent.thrust, agent.virtual, agent.setpoint = float(last.thrust), last.virtual.copy(), last.setpoint
                agent.virtual_nominal = last.virtual * (float(last.thrust) / self.vehicle.hover_thrust)
                agent.plan = np.array(last.plan)
            self._standins[i] = block
            self.lost[i] = {"agent": i, "step": k, "time": round(t, 6)}

    def _held(self, i: int, snapshot: Snapshot) -> AgentCommand:
        """The last command again (before any: hover thrust, level, the plan holding where it is)."""
        last = self._last[i]
        if last is not None:
            return last
        hp = self.scenario.planar_mpc.prediction_horizon
        hold = MPCOutcome(np.zeros(1), np.zeros(0), np.zeros(0), np.zeros(0), QPStatus.OPTIMAL, Fallback.HOLD,
                          0.0, 0)
        return AgentCommand(self.vehicle.hover_thrust, np.zeros(2), np.zeros(3),
                            np.tile(snapshot.states[i, :3], (hp + 1, 1)), hold, hold, 0, 0, {},
                            snapshot.states[i, :3].copy())

    def report(self) -> dict:
        """What the record says about the network: lost agents, deadline misses, plan delays and losses."""
        delays = np.array([a[4] for a in self.arrivals]) * 1e3
        last = max((a[3] for a in self.arrivals), default=0)
        received = {(r, s, k) for r, s, k, _, _ in self.arrivals}
        expected = lost = 0
        for s, steps in enumerate(self.published):  # plans published before the last two steps
            for r in range(self.n):
                if r == s or r in self.lost:
                    continue
                for k in steps:
                    if k < last - 1:
                        expected += 1
                        lost += (r, s, k) not in received
        wait = np.array(self.command_wait) * 1e3
        period = np.diff(self._entered) * 1e3
        out = {
            "transport": "zenoh",
            "mode": "realtime" if self.realtime else "lockstep",
            "endpoint": self.link.endpoint,
            "agents_lost": [self.lost[i] for i in sorted(self.lost)],
            "plan_delay_ms": _stats(delays),
            "plans_expected": expected,
            "plans_lost": lost,
            "command_wait_ms": _stats(wait),
            "step_ms": _stats(period),
        }
        if self.realtime:
            out.update(deadline_s=self.deadline * self.scenario.dt, deadline_misses=list(self.misses),
                       world_late_steps=self.world_late)
        return out

    def close(self) -> None:
        """Nothing runs here to stop: the agents end when the world ends the run."""


def _stats(values: np.ndarray) -> dict:
    if values.size == 0:
        return {"count": 0}
    return {"count": int(values.size), "median": round(float(np.median(values)), 4),
            "p99": round(float(np.percentile(values, 99)), 4), "max": round(float(values.max()), 4)}


def messages_csv(fleet: NetworkFleet) -> str:
    """One row per plan received: receiver, sender, step it was made, step it was reported at, delay (ms)."""
    rows = ["receiver,sender,step,reported_at_step,delay_ms"]
    rows += [f"{r},{s},{k},{at},{d * 1e3:.4f}" for r, s, k, at, d in fleet.arrivals]
    return "\r\n".join(rows) + "\r\n"


def warm_up(scenario: Scenario) -> None:
    """Load the compiled kernels a run of ``scenario`` calls (numba's cache loads each at its first
    call, which takes up to seconds): a few steps of its first three agents in this process, the
    first obstacle moved next to them; then again with plans that travel through this module's
    bytes and come late or not at all, as on a network in real time. A real-time process does this
    before it joins or starts, so that no step waits for it. Never fails the caller."""
    from ..coordination.transport import LinkModelTransport
    from ..scenario import parse_scenario
    from ..simulation import Simulation

    class Recoded(LinkModelTransport):
        def publish(self, message) -> None:
            super().publish(codec.decode_plan(codec.encode_plan(message, 0.0))[0])

    try:
        data = scenario.model_dump(mode="json")
        n = min(3, len(data["agents"]))
        data["agents"] = data["agents"][:n]
        data["failures"] = [f for f in data.get("failures", []) if f["agent"] < n]
        if data.get("obstacles"):
            start = np.array(data["agents"][0]["start"], dtype=float)
            data["obstacles"] = [dict(data["obstacles"][0], center=(start + [0.6, 0.6, -0.6]).tolist(), radius=0.2,
                                      velocity=[0.0, 0.0, 0.0])]
        for steps, comm in ((4, None), (16, {"delay_steps": 1, "loss": 0.5, "seed": 1})):
            data["duration"] = round(steps * scenario.dt, 10)
            if comm is not None:
                data["communication"] = dict(data.get("communication") or {}, **comm)
            sc = parse_scenario(data, "warm-up")
            sim = Simulation(sc, transport=Recoded(n, sc.communication) if comm is not None else None,
                             workers=1)  # (no worker processes: a fork after Zenoh started would hang)
            try:
                sim.run()
            finally:
                sim.fleet.close()
    except Exception:  # a warm-up that cannot run changes nothing but the first steps' time
        pass
