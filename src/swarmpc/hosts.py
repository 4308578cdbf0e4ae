"""Where the agents' controllers run: all in this process, or shared with worker processes.

An agent's controller needs, at step k, only its :class:`~.control.agent.Observation` and its
inbox (the plans the transport delivered), and it returns an
:class:`~.control.agent.AgentCommand` and the plan it broadcasts. A :class:`Fleet` hosts the
controllers of agents ``0..N-1``: the first block in this process, the others in ``workers - 1``
worker processes (one block each, contiguous agent ids), so that one run uses several cores.
Each agent lives in one place for the whole run (its MPCs' state, its warm starts, its own
history of sent plans), so the results are the same as with every agent in this process:
the simulator still senses, delivers and publishes in agent order.

What travels to a worker per step is what its agents' sensors and radios would give them: the
vehicles' states (one :class:`Snapshot`, from which the worker's own copy of the
:class:`~.world.World` makes each agent's observation exactly as the simulator does), the plans
published at the previous step by agents of other blocks (each once), and which plan each of its
agents holds from each sender (by (sender, step)). The worker keeps the plans it was sent and
those its own agents made, so a plan is sent once however many of its agents hold it. Its
commands come back without the MPCs' predicted trajectories (the plan has the positions; the
simulator records neither those nor the moves). Plans and commands travel as columns
(:mod:`.wire`: one array per field instead of a few small arrays per object).
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from dataclasses import dataclass

import numpy as np

from .control.agent import AgentCommand, AgentController, Observation
from .coordination.messages import PlanMessage
from .dynamics.vehicle import Vehicle
from .scenario import Scenario
from . import wire
from .world import World


@dataclass(frozen=True)
class Snapshot:
    """The vehicles at step k, time t (s): states (N, 12) and inertial velocities (N, 3), m/s."""

    step: int
    time: float
    states: np.ndarray
    velocities: np.ndarray


@dataclass(frozen=True)
class AgentInput:
    """One agent's input at one step: its observation, its inbox (sender -> plan, in the order
    the transport filled it, which decides the order of its QP rows) and whether it fails now.
    To a worker the inbox travels as the keys (sender, step) of its plans."""

    agent: int
    observation: Observation | None  # None: made by the worker from the step's Snapshot
    inbox: dict[int, PlanMessage] | tuple[tuple[int, int], ...]
    fail: bool = False

    def for_worker(self) -> "AgentInput":
        """What is sent: the inbox as plan keys, no observation (the worker makes it)."""
        inbox = self.inbox
        keys = tuple((sender, msg.step) for sender, msg in inbox.items()) if isinstance(inbox, dict) else inbox
        return AgentInput(self.agent, None, keys, self.fail)


class _Block:
    """The controllers of a contiguous block of agents, and the plans they may hold (by key)."""

    def __init__(self, scenario: Scenario, vehicle: Vehicle, solver: str, ids: range) -> None:
        self.agents = {i: AgentController(i, scenario, vehicle, solver) for i in ids}
        self.ids = ids
        self.world = World(scenario)  # for the agents' sensors (a worker makes their observations)
        self.detection = scenario.avoidance.detection_range
        self.plans: dict[tuple[int, int], PlanMessage] = {}  # what a worker was sent or made, by (sender, step)
        self._keep_from: int | None = None
        self.remote = False  # a worker's block: it keeps its own agents' plans too (they are not sent back to it)

    def handshake(self, states) -> list[PlanMessage]:
        out = [agent.initial_message(states[i]) for i, agent in self.agents.items()]
        self._keep(out)
        return out

    def _keep(self, messages) -> None:
        """A worker's block: its own agents' plans, as if it had been sent them."""
        if self.remote:
            for msg in messages:
                if msg is not None:
                    self.plans[(msg.sender, msg.step)] = msg

    def receive(self, messages: list[PlanMessage], keep_from: int | None) -> None:
        """Plans published at the previous step. After the next :meth:`step`, those older than
        ``keep_from`` (None: none) that no agent holds are forgotten."""
        plans = self.plans
        for msg in messages:
            plans[(msg.sender, msg.step)] = msg
        self._keep_from = keep_from

    def step(self, inputs: list[AgentInput], snapshot: Snapshot | None = None
             ) -> list[tuple[AgentCommand, PlanMessage | None]]:
        """Each agent's update and the plan it broadcasts (None once it has failed). Inputs
        without an observation get it from ``snapshot`` (``inputs`` cover ``ids`` in order)."""
        plans, held, out = self.plans, set(), []
        made = None
        if snapshot is not None and any(item.observation is None for item in inputs):
            s = snapshot
            made = self.world.observe(s.step, s.time, s.states, s.velocities, self.detection, self.ids)[0]
        for n, item in enumerate(inputs):
            agent = self.agents[item.agent]
            obs = item.observation if item.observation is not None else made[n]
            if item.fail:
                agent.fail(obs.state)
            inbox = item.inbox
            if not isinstance(inbox, dict):  # keys: the plans were sent before
                held.update(inbox)
                inbox = {sender: plans[(sender, step)] for sender, step in inbox}
            cmd = agent.update(obs, inbox)
            out.append((cmd, None if agent.failed else agent.message(obs)))
        if self.remote:
            self._keep([msg for _, msg in out])
        if plans and self._keep_from is not None:
            for key in [key for key in plans if key[1] < self._keep_from and key not in held]:
                del plans[key]
        return out


#: the MPC outcomes' fields a worker does not send back: the predicted trajectories and moves (the
#: simulator records neither; the plan carries the positions); they arrive as empty arrays
_NOT_SENT = frozenset(("moves", "positions", "velocities"))


def _commands_out(out: list[tuple[AgentCommand, PlanMessage | None]]) -> tuple:
    """A worker's answer to a step as columns (:mod:`.wire`): the commands (their MPC outcomes
    without :data:`_NOT_SENT`) and the plans broadcast (None for a failed agent)."""
    sent = [msg for _, msg in out if msg is not None]
    return (wire.columns([cmd for cmd, _ in out], _NOT_SENT), [msg is not None for _, msg in out],
            wire.columns(sent) if sent else None)


def _commands_in(answer: tuple) -> list[tuple[AgentCommand, PlanMessage | None]]:
    """The commands and plans of :func:`_commands_out`, made again."""
    commands, sent, plans = answer
    plans = iter(wire.rows(plans) if plans is not None else ())
    return [(cmd, next(plans) if ok else None) for cmd, ok in zip(wire.rows(commands), sent)]


def _worker(conn, scenario: Scenario, vehicle: Vehicle, solver: str, ids: range) -> None:
    """A worker process: a :class:`_Block`, answering the fleet's requests until told to stop."""
    try:
        block = _Block(scenario, vehicle, solver, ids)
        block.remote = True
        conn.send(("ok", None))
        while True:
            request = conn.recv()
            if request is None:
                break
            kind, payload = request
            if kind == "handshake":
                conn.send(("ok", block.handshake(payload)))
            else:  # "step"
                messages, keep_from, snapshot, inputs = payload
                block.receive(wire.rows(messages) if messages is not None else [], keep_from)
                conn.send(("ok", _commands_out(block.step(inputs, snapshot))))
    except Exception:  # report instead of dying silently
        conn.send(("error", traceback.format_exc()))
    finally:
        conn.close()


#: This process' block, relative to an equal share: a worker also unpickles its inputs and pickles
#: its commands, which costs more than this process' sending (measured with 100 agents on 2 cores:
#: 1.0 -> 22.7 ms per step, 1.1 -> 20.1 ms, 1.2 -> 20.6 ms).
LOCAL_SHARE = 1.1


class Fleet:
    """The N agents' controllers: agents ``0..n_local-1`` in this process, the others in worker
    processes (``workers`` blocks in all; this process' block :data:`LOCAL_SHARE` times an equal
    share, the others as equal as possible).

    ``local`` holds this process' :class:`AgentController` objects (all N with one worker)."""

    def __init__(self, scenario: Scenario, vehicle: Vehicle, solver: str, workers: int = 1) -> None:
        n = len(scenario.agents)
        workers = max(1, min(int(workers), n))
        first = min(n, round(LOCAL_SHARE * n / workers)) if workers > 1 else n
        rest = n - first
        bounds = [0] + [first + round(b * rest / (workers - 1)) for b in range(workers)] if workers > 1 else [0, n]
        self._local = _Block(scenario, vehicle, solver, range(bounds[0], bounds[1]))
        self.local: list[AgentController] = list(self._local.agents.values())
        self._remote: list[tuple[range, object, object]] = []  # (ids, connection, process)
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        for b in range(1, workers):
            ids = range(bounds[b], bounds[b + 1])
            mine, theirs = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(theirs, scenario, vehicle, solver, ids), daemon=True)
            proc.start()
            theirs.close()
            self._remote.append((ids, mine, proc))
        for ids, conn, _ in self._remote:
            self._answer(conn)
        self.failed = [False] * n

    @property
    def workers(self) -> int:
        return 1 + len(self._remote)

    @staticmethod
    def _answer(conn):
        status, payload = conn.recv()
        if status != "ok":
            raise RuntimeError(f"agent worker failed:\n{payload}")
        return payload

    def handshake(self, states) -> list[PlanMessage]:
        """Every agent's plan before step 0 (holding its start), in agent order."""
        for _, conn, _ in self._remote:
            conn.send(("handshake", states))
        out = self._local.handshake(states)
        for _, conn, _ in self._remote:
            out.extend(self._answer(conn))
        return out

    def step(self, inputs: list[AgentInput], published: list[PlanMessage], keep_from: int | None,
             snapshot: Snapshot) -> list[tuple[AgentCommand, PlanMessage | None]]:
        """One control step of every agent (``inputs`` in agent order): commands and the plans to
        publish (None for a failed agent), in agent order. ``published``: the plans published at
        the previous step (the workers keep them); ``keep_from``: the oldest plan step the
        transport can still deliver (older plans are forgotten unless an inbox holds them; None:
        keep every plan); ``snapshot``: the vehicles, from which a worker makes its agents'
        observations."""
        for ids, conn, _ in self._remote:
            items = [item.for_worker() for item in inputs[ids.start : ids.stop]]
            theirs = [msg for msg in published if msg.sender not in ids]  # a worker keeps its agents' own
            conn.send(("step", (wire.columns(theirs) if theirs else None, keep_from, snapshot, items)))
        out = self._local.step(inputs[: len(self.local)])  # inboxes as they are: no keys, no copies
        for _, conn, _ in self._remote:
            out.extend(_commands_in(self._answer(conn)))
        for item, (_, msg) in zip(inputs, out):
            self.failed[item.agent] = msg is None
        return out

    def close(self) -> None:
        """Stop the worker processes (also done when the fleet is garbage-collected)."""
        for _, conn, proc in self._remote:
            try:
                conn.send(None)
                conn.close()
            except (OSError, BrokenPipeError):
                pass
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
        self._remote = []

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
