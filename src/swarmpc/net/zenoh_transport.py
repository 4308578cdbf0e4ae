"""Plans between processes over Eclipse Zenoh (``pip install swarmpc[zenoh]``).

One process, the world, opens a Zenoh *router* listening on the endpoint it is given; every agent
opens a *client* connected to it (no other process listens, and multicast scouting is off unless
asked for). Keys, under ``swarmpc/<run>`` (the run is the scenario's name):

=====================  ==========================================================
``plan/<i>``           agent i's plan, each control step (agents -> agents)
``step``               control step k: the vehicles, failures, inboxes (world -> agents)
``cmd/<i>``            agent i's command for step k (agent -> world)
``join``               an agent asks to fly as agent i (query, answered by the world)
``end``                the run is over (world -> agents)
``alive/world``,       liveliness tokens: a process that ends, or is killed, drops
``alive/agent/<i>/<z>``  its token, which the others see at once
=====================  ==========================================================

:class:`ZenohTransport` is the :class:`~swarmpc.coordination.transport.Transport` of one agent
process: ``publish`` sends its plan at once; ``receive`` gives the newest plan that has arrived
from each other agent (a real network: what arrived, when it arrived).
"""

from __future__ import annotations

import json
import re
import threading
import time

from ..coordination.messages import PlanMessage
from . import codec

#: the locators accepted: PROTOCOL/HOST:PORT (tcp, udp, tls, quic, ws) or unixsock-stream/PATH
_LOCATOR = re.compile(r"^(?:(?:tcp|udp|tls|quic|ws)/(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.\-]+):(\d{1,5})"
                      r"|unixsock-stream/\S+)(?:#\S*)?$")


class NetworkError(Exception):
    """The network cannot be used as asked (an endpoint in use, no world there, ...)."""


def check_endpoint(text: str, option: str) -> str:
    """``text`` if it is a Zenoh locator such as ``tcp/127.0.0.1:7447``, else a ValueError naming it."""
    m = _LOCATOR.match(text or "")
    if m is None or (m.group(1) is not None and not 0 < int(m.group(1)) < 65536):
        raise ValueError(f"{option} {text!r}: expected a Zenoh locator such as tcp/127.0.0.1:7447")
    return text


def run_key(name: str) -> str:
    """The key prefix of a run: ``swarmpc/<name>`` with the name reduced to key-safe characters."""
    return "swarmpc/" + (re.sub(r"[^A-Za-z0-9_.\-]", "_", name) or "run")


def _zenoh():
    try:
        import zenoh
    except ImportError as exc:  # pragma: no cover - the extra is installed with the tests
        raise NetworkError("the networked transport needs Eclipse Zenoh: pip install 'swarmpc[zenoh]'") from exc
    return zenoh


def open_session(mode: str, listen: list[str] = (), connect: list[str] = (), scouting: bool = False):
    """A Zenoh session: ``router`` (the world) or ``client`` (an agent), listening only on ``listen``,
    multicast scouting off unless ``scouting``. Raises :class:`NetworkError` with one line."""
    zenoh = _zenoh()
    conf = {"mode": mode, "listen": {"endpoints": list(listen)}, "connect": {"endpoints": list(connect)},
            "scouting": {"multicast": {"enabled": bool(scouting)}, "delay": 0}}
    if mode == "client":
        conf["connect"]["timeout_ms"] = 0  # fail at once when the world is not (yet) there; callers retry
    try:
        return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
    except zenoh.ZError as exc:
        text = str(exc)
        if "Address already in use" in text:
            raise NetworkError(f"{listen[0]}: already in use (another world listens there?)") from None
        if mode == "client":
            raise NetworkError(f"{', '.join(connect)}: no world reachable there") from None
        raise NetworkError(f"cannot listen on {', '.join(listen)}: {text.split(' at /')[0]}") from None


def connect_client(endpoint: str, timeout: float, stop=None):
    """A client session connected to ``endpoint``, retrying until ``timeout`` s (or ``stop()``)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return open_session("client", connect=[endpoint])
        except NetworkError:
            if time.monotonic() >= deadline or (stop is not None and stop()):
                raise
            time.sleep(0.1)


def publisher(session, key: str):
    """A reliable publisher that blocks rather than drops, delivering to other processes only."""
    zenoh = _zenoh()
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                     allowed_destination=zenoh.Locality.REMOTE)


class ZenohTransport:
    """One agent's plans over Zenoh: publishes its own on ``plan/<agent>``; :meth:`drain` returns the
    plans received from the others since its last call, and :meth:`receive` the newest per sender.

    Zenoh delivers on its own threads; those only queue the bytes. Decoding happens in the
    caller's thread, in :meth:`drain` (called by :meth:`receive`)."""

    def __init__(self, session, prefix: str, agent: int, n_agents: int) -> None:
        self.agent, self.n_agents = agent, n_agents
        self._cond = threading.Condition()
        self._queue: list[tuple[bytes, float]] = []
        self._inbox: dict[int, PlanMessage] = {}
        self._gone: set[int] = set()
        self.arrivals: list[tuple[int, int, float]] = []  # (sender, step, delay s) not yet reported
        self._pub = publisher(session, f"{prefix}/plan/{agent}")
        self._sub = session.declare_subscriber(f"{prefix}/plan/*", self._on_plan)

    def _on_plan(self, sample) -> None:
        data, now = sample.payload.to_bytes(), time.time()
        with self._cond:
            self._queue.append((data, now))
            self._cond.notify_all()

    def publish(self, message: PlanMessage) -> None:
        self._pub.put(codec.encode_plan(message, time.time()))

    def drain(self) -> list[PlanMessage]:
        """The plans arrived since the last call, decoded (the newest per sender updated)."""
        with self._cond:
            queue, self._queue = self._queue, []
        out = []
        for data, arrived in queue:
            try:
                msg, sent = codec.decode_plan(data)
            except codec.WireError:
                continue
            if msg.sender == self.agent or not 0 <= msg.sender < self.n_agents or msg.sender in self._gone:
                continue
            out.append(msg)
            self.arrivals.append((msg.sender, msg.step, arrived - sent))
            old = self._inbox.get(msg.sender)
            if old is None or msg.step >= old.step:
                self._inbox[msg.sender] = msg
        return out

    def forget(self, sender: int) -> None:
        """No plan from ``sender`` any more (its process is gone: its last plan no longer holds)."""
        self._gone.add(sender)
        self._inbox.pop(sender, None)

    def receive(self, agent: int) -> dict[int, PlanMessage]:
        self.drain()
        return self._inbox

    def end_step(self) -> None:
        """Nothing to do: a plan travels as soon as it is published."""

    def wait(self, timeout: float) -> None:
        """Until a plan arrives or ``timeout`` s pass."""
        with self._cond:
            if not self._queue:
                self._cond.wait(timeout)

    def take_arrivals(self) -> list[tuple[int, int, float]]:
        out, self.arrivals = self.arrivals, []
        return out

    def close(self) -> None:
        for entity in (self._sub, self._pub):
            try:
                entity.undeclare()
            except Exception:
                pass
