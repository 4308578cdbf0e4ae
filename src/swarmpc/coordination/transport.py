"""How plan messages travel between agents.

Agents talk only through a :class:`Transport`: ``publish`` at the end of their step,
``receive`` at the start of the next. The in-process implementation delivers everything
published during step k at step k+1, which is the paper's "previous time-step" exchange.
A networked transport implements the same two calls.
"""

from __future__ import annotations

from typing import Protocol

from .messages import PlanMessage


class Transport(Protocol):
    def publish(self, message: PlanMessage) -> None:
        """Send this agent's plan to the others."""

    def receive(self, agent: int) -> dict[int, PlanMessage]:
        """The newest plan received by ``agent`` from each other agent (by sender)."""

    def end_step(self) -> None:
        """Called once per control step after every agent has published."""


class InProcessTransport:
    """All agents in one process; messages published at step k are readable from step k+1."""

    def __init__(self, n_agents: int) -> None:
        self.n_agents = n_agents
        self._pending: list[PlanMessage] = []
        self._inbox: list[dict[int, PlanMessage]] = [{} for _ in range(n_agents)]

    def publish(self, message: PlanMessage) -> None:
        self._pending.append(message)

    def receive(self, agent: int) -> dict[int, PlanMessage]:
        return self._inbox[agent]

    def end_step(self) -> None:
        for msg in self._pending:
            for agent in range(self.n_agents):
                if agent != msg.sender:
                    self._inbox[agent][msg.sender] = msg
        self._pending = []
