"""Coordination between agents: messages, transport, avoidance constraints."""
