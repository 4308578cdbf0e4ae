"""What world and agents send each other over the network, as raw bytes with a small header.

Three messages, all little-endian, floats as IEEE doubles (so values travel exactly and a
lock-step run over the network records the same numbers as in one process):

* **plan** (agent -> agents, and inside a command): :class:`~swarmpc.coordination.messages.PlanMessage`
  with the sender's wall-clock send time (to measure delivery delay);
* **step** (world -> agents): control step k, time t, the vehicles' states and inertial velocities
  (from which each agent's sensors are simulated), which agents fail now, which are lost (their
  process is gone), and, in lock-step, which plans (sender, step) each agent's inbox holds;
* **command** (agent -> world): the agent's command for step k (thrust, set-point, what the MPCs
  did), its plan, and the plans it received since its previous command (sender, step, delay).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from ..control.agent import AgentCommand
from ..control.altitude import Fallback, MPCOutcome
from ..control.qp import QPStatus
from ..coordination.messages import PlanMessage

_PLAN = struct.Struct("<4sIiIddd")  # magic, sender, step, rows, time, radius, sent (wall clock, s)
_STEP = struct.Struct("<4siiIIBd")  # magic, step, keep_from, n, pairs, flags, time
_CMD = struct.Struct("<4sIiBIIII")  # magic, agent, step, has message, plan rows, plan-step pairs, n, received
_PLAN_MAGIC, _STEP_MAGIC, _CMD_MAGIC = b"SWP1", b"SWS1", b"SWC1"
_NO_KEEP = -(2**31)  # keep_from None
_STATUS = list(QPStatus)
_FALLBACK = list(Fallback)
_EMPTY = np.zeros(0)
_EMPTY.setflags(write=False)
_NUMBERS = 23  # the command's numeric fields (see encode_command)


class WireError(ValueError):
    """Bytes that are not a message of this format."""


def _array(buf: bytes, offset: int, count: int, dtype, shape=None) -> tuple[np.ndarray, int]:
    """``count`` items of ``dtype`` at ``offset`` (an aligned, writable copy) and the next offset."""
    dt = np.dtype(dtype)
    end = offset + count * dt.itemsize
    if end > len(buf):
        raise WireError("message too short")
    out = np.frombuffer(buf, dtype=dt, count=count, offset=offset).copy()
    return (out if shape is None else out.reshape(shape)), end


def encode_plan(msg: PlanMessage, sent: float) -> bytes:
    pos = np.ascontiguousarray(msg.positions, dtype="<f8")
    head = _PLAN.pack(_PLAN_MAGIC, msg.sender, msg.step, pos.shape[0], msg.time, msg.radius, sent)
    return head + pos.tobytes() + np.ascontiguousarray(msg.velocity, dtype="<f8").tobytes()


def decode_plan(buf: bytes) -> tuple[PlanMessage, float]:
    """The plan and its wall-clock send time."""
    if len(buf) < _PLAN.size or buf[:4] != _PLAN_MAGIC:
        raise WireError("not a plan message")
    _, sender, step, rows, t, radius, sent = _PLAN.unpack_from(buf)
    pos, off = _array(buf, _PLAN.size, rows * 3, "<f8", (rows, 3))
    vel, _ = _array(buf, off, 3, "<f8")
    for a in (pos, vel):  # read-only, as a plan made in this process is (and as compiled code expects)
        a.setflags(write=False)
    return PlanMessage(sender, step, t, pos, vel, radius), sent


@dataclass(frozen=True)
class StepMessage:
    """The world's message at step k (k = -1: the handshake, every agent announces its start)."""

    step: int
    time: float
    states: np.ndarray  # (N, 12)
    velocities: np.ndarray  # (N, 3)
    fail: np.ndarray  # (N,) bool: fails now
    lost: np.ndarray  # (N,) bool: its process is gone (its plans no longer describe it)
    inboxes: tuple[tuple[tuple[int, int], ...], ...] | None  # per agent, (sender, step) held; None in real time
    keep_from: int | None


def encode_step(msg: StepMessage) -> bytes:
    n = msg.states.shape[0]
    inboxes = msg.inboxes
    counts = np.array([len(box) for box in inboxes] if inboxes is not None else [], dtype="<i4")
    pairs = np.array([key for box in inboxes for key in box] if inboxes is not None else [], dtype="<i4")
    flags = 1 if inboxes is not None else 0
    keep = _NO_KEEP if msg.keep_from is None else int(msg.keep_from)
    head = _STEP.pack(_STEP_MAGIC, msg.step, keep, n, len(pairs), flags, msg.time)
    return b"".join((head, np.ascontiguousarray(msg.states, "<f8").tobytes(),
                     np.ascontiguousarray(msg.velocities, "<f8").tobytes(), np.asarray(msg.fail, "u1").tobytes(),
                     np.asarray(msg.lost, "u1").tobytes(), counts.tobytes(), pairs.reshape(-1).tobytes()))


def decode_step(buf: bytes) -> StepMessage:
    if len(buf) < _STEP.size or buf[:4] != _STEP_MAGIC:
        raise WireError("not a step message")
    _, step, keep, n, n_pairs, flags, t = _STEP.unpack_from(buf)
    states, off = _array(buf, _STEP.size, n * 12, "<f8", (n, 12))
    vel, off = _array(buf, off, n * 3, "<f8", (n, 3))
    fail, off = _array(buf, off, n, "u1")
    lost, off = _array(buf, off, n, "u1")
    inboxes = None
    if flags & 1:
        counts, off = _array(buf, off, n, "<i4")
        pairs, off = _array(buf, off, 2 * n_pairs, "<i4", (n_pairs, 2))
        pairs, ends = pairs.tolist(), np.cumsum(counts).tolist()
        inboxes = tuple(tuple(tuple(p) for p in pairs[a:b]) for a, b in zip([0] + ends[:-1], ends))
    return StepMessage(step, t, states, vel, fail.astype(bool), lost.astype(bool), inboxes,
                       None if keep == _NO_KEEP else keep)


@dataclass(frozen=True)
class CommandMessage:
    """An agent's answer to step k: its command, the plan it broadcast (None once failed), the step
    of the newest plan it holds from each agent (-1: none), and the plans received since its last
    command as rows (sender, step) with their delay (s, wall clock)."""

    agent: int
    step: int
    command: AgentCommand
    message: PlanMessage | None
    held: np.ndarray  # (N,) int
    received: np.ndarray  # (R, 2) int
    delays: np.ndarray  # (R,) s


def _outcome_numbers(o: MPCOutcome) -> list[float]:
    return [_STATUS.index(o.status), _FALLBACK.index(o.fallback), o.solve_time, o.iterations]


def encode_command(agent: int, step: int, cmd: AgentCommand, message: PlanMessage | None, held: np.ndarray,
                   received: list[tuple[int, int, float]]) -> bytes:
    """What the world records of a command (the MPCs' predicted trajectories and moves stay with
    the agent, as with worker processes)."""
    a, p = cmd.altitude, cmd.planar
    ref = cmd.reference if cmd.reference is not None else np.full(3, np.nan)
    numbers = np.array([cmd.thrust, *cmd.virtual, *cmd.setpoint, *ref, *_outcome_numbers(a), *_outcome_numbers(p),
                        p.slack, p.near_slack, cmd.n_agent_rows, cmd.n_obstacle_rows, a.slack, a.near_slack],
                       dtype="<f8")
    assert numbers.size == _NUMBERS
    plan = np.ascontiguousarray(cmd.plan, dtype="<f8")
    steps = np.array(list(cmd.plan_steps.items()), dtype="<i4").reshape(-1, 2)
    rec = np.array([(s, k) for s, k, _ in received], dtype="<i4").reshape(-1, 2)
    delays = np.array([d for _, _, d in received], dtype="<f8")
    head = _CMD.pack(_CMD_MAGIC, agent, step, message is not None, plan.shape[0], steps.shape[0], held.size,
                     rec.shape[0])
    tail = encode_plan(message, 0.0) if message is not None else b""
    return b"".join((head, numbers.tobytes(), plan.tobytes(), steps.tobytes(),
                     np.asarray(held, "<i4").tobytes(), rec.tobytes(), delays.tobytes(), tail))


def decode_command(buf: bytes) -> CommandMessage:
    if len(buf) < _CMD.size or buf[:4] != _CMD_MAGIC:
        raise WireError("not a command message")
    _, agent, step, has_msg, rows, n_steps, n, n_rec = _CMD.unpack_from(buf)
    v, off = _array(buf, _CMD.size, _NUMBERS, "<f8")
    plan, off = _array(buf, off, rows * 3, "<f8", (rows, 3))
    steps, off = _array(buf, off, 2 * n_steps, "<i4", (n_steps, 2))
    held, off = _array(buf, off, n, "<i4")
    rec, off = _array(buf, off, 2 * n_rec, "<i4", (n_rec, 2))
    delays, off = _array(buf, off, n_rec, "<f8")
    message = decode_plan(buf[off:])[0] if has_msg else None
    nums = v.tolist()

    def outcome(at: int, slack: float, near: float) -> MPCOutcome:
        return MPCOutcome(_EMPTY, _EMPTY, _EMPTY, _EMPTY, _STATUS[int(nums[at])], _FALLBACK[int(nums[at + 1])],
                          nums[at + 2], int(nums[at + 3]), slack, near)

    # 0 thrust, 1-2 virtual, 3-5 set-point, 6-8 reference, 9-12 and 13-16 the MPCs (status, fallback,
    # time, iterations), 17-18 planar slack, near slack, 19-20 rows, 21-22 altitude slack, near slack
    altitude = outcome(9, nums[21], nums[22])
    planar = outcome(13, nums[17], nums[18])
    ref = v[6:9].copy() if not np.isnan(v[6]) else None
    cmd = AgentCommand(nums[0], v[1:3].copy(), v[3:6].copy(), plan, altitude, planar, int(nums[19]), int(nums[20]),
                       {int(a): int(b) for a, b in steps.tolist()}, ref)
    return CommandMessage(agent, step, cmd, message, held, rec, delays)
