"""The world's side of the network: a Zenoh router, the agents joining it, their presence, their commands.

An agent declares its liveliness token ``alive/agent/<i>/<zid>``, then joins by a query on ``join``
(its id, its Zenoh id, the scenario's fingerprint); the world answers yes, or why not (an id
already flying, an id out of range, another scenario, a run already started). When it is ready
to fly (its kernels loaded) it says so by a second query. The world counts an agent as present
while its token exists, and as lost (crashed, killed, cut off) when it goes; one that goes before
the start frees its id.
"""

from __future__ import annotations

import hashlib
import json
import threading
import time

from ..scenario import Scenario
from . import codec
from .zenoh_transport import NetworkError, open_session, publisher, run_key


def fingerprint(scenario: Scenario) -> str:
    """Equal for equal scenarios (every key, defaults included)."""
    text = json.dumps(scenario.model_dump(mode="json"), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class WorldLink:
    """The router session of a world listening on ``listen`` for the scenario's N agents.

    Zenoh calls the callbacks on its own threads; they only record and notify (``_cond``)."""

    def __init__(self, scenario: Scenario, listen: str, realtime: bool, scouting: bool = False) -> None:
        self.n = len(scenario.agents)
        self.prefix = run_key(scenario.name)
        self.endpoint = listen
        self.realtime = realtime
        self._fingerprint = fingerprint(scenario)
        self._cond = threading.Condition()
        self.joined: dict[int, str] = {}  # agent -> zid of the process flying it
        self.present: set[int] = set()  # joined agents whose token exists
        self.ready: set[int] = set()  # joined agents ready to fly
        self._tokens: set[tuple[int, str]] = set()  # every agent token that exists
        self.lost: dict[int, float] = {}  # agent -> wall time (monotonic) its token went, after the start
        self.started = False
        self._commands: dict[int, dict[int, bytes]] = {}  # step -> agent -> bytes (step -1: handshake plans)
        self.late: list[bytes] = []  # commands that came after their step was closed (real time)
        self._open_steps: set[int] = set()
        self.session = open_session("router", listen=[listen], scouting=scouting)
        self._entities = []
        try:
            live = self.session.liveliness()
            self._token = live.declare_token(f"{self.prefix}/alive/world")
            self._entities += [
                self.session.declare_queryable(f"{self.prefix}/join", self._on_join),
                live.declare_subscriber(f"{self.prefix}/alive/agent/**", self._on_token, history=True),
                self.session.declare_subscriber(f"{self.prefix}/cmd/*", self._on_command),
            ]
            self._step_pub = publisher(self.session, f"{self.prefix}/step")
            self._end_pub = publisher(self.session, f"{self.prefix}/end")
        except BaseException:
            self.close()
            raise

    # -- callbacks (Zenoh's threads) ---------------------------------------------------------
    def _on_join(self, query) -> None:
        try:
            ask = json.loads(query.payload.to_bytes()) if query.payload is not None else {}
            agent, zid = int(ask.get("agent", -1)), str(ask.get("zid", ""))
        except (ValueError, TypeError, AttributeError):
            agent, zid = -1, ""
        with self._cond:
            if not 0 <= agent < self.n:
                error = f"agent id {agent} out of range: this scenario has agents 0..{self.n - 1}"
            elif ask.get("scenario") != self._fingerprint:
                error = "the agent's scenario differs from the world's (same file and options on both sides?)"
            elif self.started:
                error = "the run has already started"
            elif agent in self.joined and self.joined[agent] != zid:
                error = f"agent {agent} is already flying (another process joined as agent {agent})"
            elif (agent, zid) not in self._tokens:
                error = "no liveliness token from the agent (declare it before joining)"
            else:
                error = None
                self.joined[agent] = zid
                self.present.add(agent)
                if ask.get("ready"):
                    self.ready.add(agent)
            self._cond.notify_all()
        answer = {"ok": error is None, "error": error, "mode": "realtime" if self.realtime else "lockstep"}
        query.reply(f"{self.prefix}/join", json.dumps(answer).encode())

    def _on_token(self, sample) -> None:
        parts = str(sample.key_expr).rsplit("/", 2)
        try:
            agent, zid = int(parts[-2]), parts[-1]
        except (ValueError, IndexError):
            return
        put = str(sample.kind).endswith("PUT")
        with self._cond:
            (self._tokens.add if put else self._tokens.discard)((agent, zid))
            if self.joined.get(agent) != zid:
                return
            if put:
                self.present.add(agent)
            else:
                self.present.discard(agent)
                if self.started:
                    self.lost.setdefault(agent, time.monotonic())
                else:  # gone before the start: its place is free again
                    del self.joined[agent]
                    self.ready.discard(agent)
            self._cond.notify_all()

    def _on_command(self, sample) -> None:
        data = sample.payload.to_bytes()
        try:
            agent = int(str(sample.key_expr).rsplit("/", 1)[-1])
            step = codec.decode_plan(data)[0].step if data[:4] == b"SWP1" else int.from_bytes(data[8:12], "little",
                                                                                              signed=True)
        except (ValueError, codec.WireError):
            return
        with self._cond:
            if step in self._open_steps:
                self._commands.setdefault(step, {})[agent] = data
                self._cond.notify_all()
            else:
                self.late.append(data)

    # -- the world's calls ----------------------------------------------------------------------
    def wait_for_agents(self, timeout: float | None = None, abort=None) -> None:
        """Until all N agents have joined, are present and ready; then the run is started (no more joins).
        Raises :class:`NetworkError` after ``timeout`` s, or when ``abort()`` says why."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while len(self.present & self.ready) < self.n:
                why = abort() if abort is not None else None
                if why:
                    raise NetworkError(why)
                if deadline is not None and time.monotonic() > deadline:
                    missing = sorted(set(range(self.n)) - (self.present & self.ready))
                    raise NetworkError(f"agents {missing} did not join within {timeout:g} s")
                self._cond.wait(0.1)
            self.started = True

    def open_step(self, step: int) -> None:
        with self._cond:
            self._open_steps.add(step)

    def send_step(self, message: codec.StepMessage) -> None:
        self._step_pub.put(codec.encode_step(message))

    def collect(self, step: int, deadline: float | None, timeout: float) -> dict[int, bytes]:
        """The answers to ``step`` from every agent not lost, waiting until they are all in, or (real
        time) until ``deadline`` (monotonic); lock-step raises NetworkError after ``timeout`` s."""
        give_up = time.monotonic() + timeout
        with self._cond:
            while True:
                got = self._commands.get(step, {})
                if all(i in got or i in self.lost for i in range(self.n)):
                    break
                now = time.monotonic()
                if deadline is not None and now >= deadline:
                    break
                if deadline is None and now > give_up:
                    waiting = [i for i in range(self.n) if i not in got and i not in self.lost]
                    raise NetworkError(f"agents {waiting} did not answer step {step} within {timeout:g} s")
                self._cond.wait(min(0.1, deadline - now) if deadline is not None else 0.1)
            self._open_steps.discard(step)
            return self._commands.pop(step, {})

    def take_late(self) -> list[bytes]:
        """The commands that came after their step was closed, since the last call."""
        with self._cond:
            late, self.late = self.late, []
        return late

    def lost_now(self) -> dict[int, float]:
        with self._cond:
            return dict(self.lost)

    def end(self, reason: str = "done") -> None:
        """Tell the agents the run is over."""
        try:
            self._end_pub.put(reason.encode())
        except Exception:
            pass

    def close(self) -> None:
        for entity in self._entities + [getattr(self, name, None) for name in ("_step_pub", "_end_pub", "_token")]:
            if entity is not None:
                try:
                    entity.undeclare()
                except Exception:
                    pass
        self._entities = []
        self.session.close()
