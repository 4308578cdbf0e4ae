"""Agents as processes over a network (Eclipse Zenoh, ``pip install swarmpc[zenoh]``).

``swarmpc world`` owns the plant, the attitude inner loop, the clock, sensing and the record;
``swarmpc agent`` runs one agent's controller, on this machine or another. See docs/network.md.

Modules: :mod:`.zenoh_transport` (sessions, keys, :class:`~.zenoh_transport.ZenohTransport`),
:mod:`.codec` (the messages' bytes), :mod:`.link` (the world's side of the network),
:mod:`.world` (:class:`~.world.NetworkFleet`), :mod:`.agent` (the agent process), :mod:`.cli`.
Nothing here imports Zenoh until a session is opened.
"""
