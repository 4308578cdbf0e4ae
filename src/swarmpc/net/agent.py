"""An agent process: one agent's controller, connected to a world (:mod:`.world`) over Zenoh.

It joins the world as agent I, then answers every step the world sends: it simulates its
sensors from the vehicles' states the world sends (as a worker process does, :mod:`~swarmpc.hosts`),
runs its MPCs on the plans it has, publishes its plan to the other agents and sends its command
to the world. In lock-step the world says which plans its inbox holds and the agent waits for
them; in real time it uses the newest plan that has arrived from each agent and answers the newest
step (a step it was too late for is skipped). It ends when the world ends the run, or, within
about a second, when the world is gone.
"""

from __future__ import annotations

import json
import threading
import time

import numpy as np

from ..hosts import AgentInput, Snapshot, _Block
from ..scenario import Scenario
from ..dynamics.vehicle import vehicle_of
from . import codec
from .link import fingerprint
from .zenoh_transport import NetworkError, ZenohTransport, connect_client, publisher, run_key

#: lock-step: how long to wait for a plan the world says has been sent (s)
PLAN_TIMEOUT = 30.0


class WorldGone(Exception):
    """The world ended (or was killed) before ending the run."""


class AgentProcess:
    """Agent ``agent``'s controller behind a client session (open: :func:`run_agent`)."""

    def __init__(self, scenario: Scenario, agent: int, session) -> None:
        self.scenario, self.agent, self.session = scenario, agent, session
        self.n = len(scenario.agents)
        self.prefix = prefix = run_key(scenario.name)
        self._cond = threading.Condition()
        self._steps: list[bytes] = []
        self.ended: str | None = None
        self.world_present: bool | None = None
        self._entities = []
        self.transport: ZenohTransport | None = None
        self._token = None
        live = session.liveliness()
        self._entities += [
            live.declare_subscriber(f"{prefix}/alive/world", self._on_world, history=True),
            session.declare_subscriber(f"{prefix}/step", self._on_step),
            session.declare_subscriber(f"{prefix}/end", self._on_end),
        ]
        self._cmd = publisher(session, f"{prefix}/cmd/{agent}")
        self.transport = ZenohTransport(session, prefix, agent, self.n)
        self.block = _Block(scenario, vehicle_of(scenario), scenario.simulation.solver.value, range(agent, agent + 1))
        self.block.remote = True  # keeps its own plans with those received (lock-step inboxes name them)
        self.steps_done = 0

    # -- callbacks (Zenoh's threads) ---------------------------------------------------------
    def _on_world(self, sample) -> None:
        with self._cond:
            self.world_present = str(sample.kind).endswith("PUT")
            self._cond.notify_all()

    def _on_step(self, sample) -> None:
        with self._cond:
            self._steps.append(sample.payload.to_bytes())
            self._cond.notify_all()

    def _on_end(self, sample) -> None:
        with self._cond:
            self.ended = sample.payload.to_bytes().decode(errors="replace") or "done"
            self._cond.notify_all()

    # -- joining --------------------------------------------------------------------------------
    def join(self, timeout: float = 10.0, ready: bool = False) -> str:
        """Ask the world to fly as this agent (``ready``: say it is ready to fly); the world's mode
        ("lockstep" or "realtime"). Raises ValueError (refused: the world's reason) or
        NetworkError (no world for this scenario there)."""
        zid = str(self.session.zid())
        if self._token is None:  # first: the world frees the id if this process goes before the start
            self._token = self.session.liveliness().declare_token(f"{self.prefix}/alive/agent/{self.agent}/{zid}")
        ask = {"agent": self.agent, "zid": zid, "scenario": fingerprint(self.scenario), "ready": ready}
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for reply in self.session.get(f"{self.prefix}/join", payload=json.dumps(ask).encode(), timeout=2.0):
                if reply.ok is None:
                    continue
                answer = json.loads(reply.ok.payload.to_bytes())
                if answer.get("ok"):
                    return answer.get("mode", "lockstep")
                error = answer.get("error") or "refused by the world"
                if not error.startswith("no liveliness token"):  # (else the token is on its way: ask again)
                    raise ValueError(error)
            time.sleep(0.1)
        raise NetworkError(f"no world flying scenario {self.scenario.name!r} answered within {timeout:g} s")

    # -- flying ---------------------------------------------------------------------------------
    def _next_step(self, realtime: bool) -> codec.StepMessage | None:
        """The next step to answer (real time: the newest sent), or None once the run is over."""
        with self._cond:
            while True:
                if self._steps:
                    if realtime:
                        data, self._steps = self._steps[-1], []
                    else:
                        data = self._steps.pop(0)
                    return codec.decode_step(data)
                if self.ended is not None:
                    return None
                if self.world_present is False:
                    self._cond.wait(0.3)  # an end message may still be on its way
                    if self.ended is None and not self._steps:
                        raise WorldGone("the world ended before the end of the run")
                    continue
                self._cond.wait(0.1)

    def _lockstep_inbox(self, keys: tuple[tuple[int, int], ...], keep_from: int | None) -> None:
        """Until every plan of ``keys`` is held (own plans are kept by the block)."""
        block, transport = self.block, self.transport
        deadline = time.monotonic() + PLAN_TIMEOUT
        while True:
            block.receive(transport.drain(), keep_from)
            if all(key in block.plans for key in keys):
                return
            if self.world_present is False and self.ended is None:
                raise WorldGone("the world ended before the end of the run")
            if time.monotonic() > deadline:
                missing = [key for key in keys if key not in block.plans]
                raise NetworkError(f"plans {missing} never arrived")
            transport.wait(0.05)

    def fly(self, realtime: bool) -> int:
        """Answer the world's steps until it ends the run; the number of steps answered."""
        agent, transport = self.agent, self.transport
        held = np.full(self.n, -1, dtype=np.int32)
        while True:
            msg = self._next_step(realtime)
            if msg is None:
                return self.steps_done
            if msg.step < 0:  # the handshake: announce the start
                plan = self.block.handshake(msg.states)[0]
                transport.publish(plan)
                self._cmd.put(codec.encode_plan(plan, time.time()))
                continue
            snapshot = Snapshot(msg.step, msg.time, msg.states, msg.velocities)
            if realtime:
                for sender in np.flatnonzero(msg.lost).tolist():
                    transport.forget(sender)
                inbox = transport.receive(agent)
                self.block.receive([], msg.keep_from)
                item = AgentInput(agent, None, inbox, bool(msg.fail[agent]))
                held[:] = -1
                for sender, plan in inbox.items():
                    held[sender] = plan.step
            else:
                keys = msg.inboxes[agent]
                self._lockstep_inbox(keys, msg.keep_from)
                item = AgentInput(agent, None, keys, bool(msg.fail[agent]))
                held[:] = -1
                for sender, step in keys:
                    held[sender] = step
            cmd, plan = self.block.step([item], snapshot)[0]
            if plan is not None:
                transport.publish(plan)
            self._cmd.put(codec.encode_command(agent, msg.step, cmd, plan, held, transport.take_arrivals()))
            self.steps_done += 1

    def close(self) -> None:
        for entity in self._entities + [self._cmd, self._token]:
            if entity is not None:
                try:
                    entity.undeclare()
                except Exception:
                    pass
        if self.transport is not None:
            self.transport.close()
        self._entities = []


def run_agent(scenario: Scenario, agent: int, connect: str, wait: float = 30.0, say=print) -> int:
    """Fly agent ``agent`` of ``scenario`` for the world at ``connect`` until the run ends.

    Returns the number of steps answered. Raises ValueError (bad input: id out of range, refused
    by the world), NetworkError (no world), WorldGone (the world ended first)."""
    n = len(scenario.agents)
    if not 0 <= agent < n:
        raise ValueError(f"--id {agent}: out of range; scenario {scenario.name!r} has agents 0..{n - 1}")
    from .world import warm_up

    session = connect_client(connect, wait)
    proc = None
    try:
        proc = AgentProcess(scenario, agent, session)
        mode = proc.join(timeout=wait)  # the id is this process' (or a clear refusal, at once)
        if mode == "realtime":
            warm_up(scenario)  # the kernels loaded before the run: no step waits for them
        proc.join(timeout=wait, ready=True)
        say(f"agent {agent}: joined the world at {connect} ({mode})")
        steps = proc.fly(mode == "realtime")
        say(f"agent {agent}: run over ({proc.ended}, {steps} steps answered)")
        return steps
    finally:
        if proc is not None:
            proc.close()
        session.close()
