"""Plan messages: the packed header and buffer, and pickling."""

from __future__ import annotations

import numpy as np


def test_plan_message_packed_header_and_buffer():
    """``packed`` is the plan with its header, the same whether made from a plan or in a buffer,
    and survives pickling (a worker rebuilds it)."""
    import pickle

    from swarmpc.coordination.messages import PlanMessage, plan_buffer

    rng = np.random.default_rng(3)
    plan = rng.normal(size=(41, 3))
    buffer = plan_buffer(41)
    buffer[2:] = plan
    made = PlanMessage(4, 17, 0.34, plan, np.ones(3), 0.25)
    held = PlanMessage.in_buffer(4, 17, 0.34, buffer, np.ones(3), 0.25)
    for msg in (made, held, pickle.loads(pickle.dumps(held))):
        np.testing.assert_array_equal(msg.packed[0], [41, 17, 4])
        np.testing.assert_array_equal(msg.packed[1], [0.25, 0.0, 0.0])
        np.testing.assert_array_equal(msg.packed[2:], plan)
        np.testing.assert_array_equal(msg.positions, plan)
        assert (msg.sender, msg.step, msg.time, msg.radius) == (4, 17, 0.34, 0.25)
        assert not msg.packed.flags.writeable
    assert np.shares_memory(held.positions, buffer)
