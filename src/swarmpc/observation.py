"""What one agent measures at a control step, in swarmpc's frames, made from any simulator's.

swarmpc's controllers work in the paper's frames: an inertial NED frame {I} (x north, y east,
z down, so gravity is +g along z) and a body frame {B} that is forward-right-down (FRD), with
ZYX Euler angles (phi, theta, psi) and body velocities (eq. 1). Many simulators (RotorPy,
Gazebo, PyBullet, Isaac) use a z-up world and a forward-left-up (FLU) body instead. The two are
related by D = diag(1, -1, -1) on both frames: p_NED = D p_zup, R_NED = D R_zup D, and body
vectors (velocity, rates) are D times the FLU ones. So roll is unchanged and pitch and yaw
change sign.

Build an :class:`Observation` with the constructor that matches your data:

- :meth:`Observation.from_state`: swarmpc's own 12-vector
  ``[x y z phi theta psi u v w p q r]`` (NED, Euler, body velocity);
- :meth:`Observation.from_ned`: NED position, a velocity in the inertial or the body frame,
  and Euler angles or a quaternion;
- :meth:`Observation.from_zup`: the same in a z-up world with an FLU body.

Quaternions are scalar-last ``(x, y, z, w)`` (SciPy's and RotorPy's order) unless
``scalar_first=True``; they rotate body vectors into the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .coordination.sensing import NO_AGENTS, SensedAgents, SensedObstacle
from .dynamics.state import ANG, POS, RATE_B, STATE_DIM, VEL_B

#: z-up world / FLU body -> NED world / FRD body (and back: D is its own inverse)
FLIP = np.array([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Observation:
    """What an agent measures at control step k.

    step: k (0, 1, 2, ...). time: t_k, s. state: (12,) ``[x y z phi theta psi u v w p q r]``
    (NED position m, ZYX Euler angles rad, body velocity m/s, body rates rad/s; eqs. 1-3).
    obstacles: the obstacles the sensor reports within d_thres (NED). neighbours: the other
    vehicles it reports (used for those whose plan has not arrived). velocity: (3,) its inertial
    velocity v_I = R v_B (eq. 1a), m/s, if known (else computed from ``state``).
    """

    step: int
    time: float
    state: np.ndarray
    obstacles: tuple[SensedObstacle, ...] = ()
    neighbours: SensedAgents = NO_AGENTS
    velocity: np.ndarray | None = None

    # -- constructors for the usual conventions ------------------------------------------------
    @classmethod
    def from_state(cls, step: int, time: float, state, *, obstacles: Sequence[SensedObstacle] = (),
                   neighbours: SensedAgents = NO_AGENTS) -> "Observation":
        """From swarmpc's 12-state (NED, Euler angles, body velocity and rates)."""
        return cls(int(step), float(time), state_vector(state), tuple(obstacles), neighbours)

    @classmethod
    def from_ned(cls, step: int, time: float, position, velocity, *, euler=None, quaternion=None,
                 body_rates=(0.0, 0.0, 0.0), velocity_frame: str = "inertial", scalar_first: bool = False,
                 obstacles: Sequence[SensedObstacle] = (), neighbours: SensedAgents = NO_AGENTS) -> "Observation":
        """From an NED world and an FRD body: position (3,) m; velocity (3,) m/s in
        ``velocity_frame`` "inertial" or "body"; the attitude as ``euler`` (phi, theta, psi) rad
        (ZYX) or as a body-to-world ``quaternion``; body rates (p, q, r) rad/s."""
        rot = _attitude(euler, quaternion, scalar_first)
        return cls._from_rotation(step, time, position, velocity, rot, body_rates, velocity_frame, obstacles,
                                  neighbours)

    @classmethod
    def from_zup(cls, step: int, time: float, position, velocity, *, euler=None, quaternion=None,
                 body_rates=(0.0, 0.0, 0.0), velocity_frame: str = "inertial", scalar_first: bool = False,
                 obstacles: Sequence[SensedObstacle] = (), neighbours: SensedAgents = NO_AGENTS) -> "Observation":
        """From a z-up world and an FLU body (the arguments as in :meth:`from_ned`, in those
        frames). Obstacles and neighbours are given in the z-up world too and converted."""
        rot = FLIP[:, None] * _attitude(euler, quaternion, scalar_first) * FLIP[None, :]  # D R D
        body_rates = FLIP * _vector(body_rates, "body_rates")
        velocity = FLIP * _vector(velocity, "velocity")
        position = FLIP * _vector(position, "position")
        obstacles = tuple(SensedObstacle(FLIP * np.asarray(o.center, float), o.radius,
                                         FLIP * np.asarray(o.velocity, float), o.index) for o in obstacles)
        if len(neighbours):
            neighbours = SensedAgents(neighbours.agents, neighbours.positions * FLIP, neighbours.velocities * FLIP,
                                      neighbours.radius)
        return cls._from_rotation(step, time, position, velocity, rot, body_rates, velocity_frame, obstacles,
                                  neighbours)

    def with_sensing(self, obstacles: Sequence[SensedObstacle] = (), neighbours: SensedAgents = NO_AGENTS
                     ) -> "Observation":
        """The same measurement with the sensor's reports replaced (NED, as
        :meth:`swarmpc.World.observations` makes them): for a loop that measures its own state in
        another convention and takes the sensing from swarmpc's world."""
        return Observation(self.step, self.time, self.state, tuple(obstacles), neighbours, self.velocity)

    @classmethod
    def _from_rotation(cls, step, time, position, velocity, rot, body_rates, velocity_frame, obstacles, neighbours):
        if velocity_frame not in ("inertial", "body"):
            raise ValueError(f"velocity_frame must be 'inertial' or 'body', not {velocity_frame!r}")
        velocity = _vector(velocity, "velocity")
        v_body = rot.T @ velocity if velocity_frame == "inertial" else velocity
        v_inertial = velocity if velocity_frame == "inertial" else rot @ velocity
        state = np.empty(STATE_DIM)
        state[POS] = _vector(position, "position")
        state[ANG] = euler_from_rotation(rot)
        state[VEL_B] = v_body
        state[RATE_B] = _vector(body_rates, "body_rates")
        return cls(int(step), float(time), state_vector(state), tuple(obstacles), neighbours, v_inertial)


def _vector(value, name: str, size: int = 3) -> np.ndarray:
    out = np.asarray(value, dtype=float)
    if out.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name} must be finite, got {out}")
    return out


def state_vector(state) -> np.ndarray:
    """``state`` as a float (12,) array, checked: the shape ([x y z phi theta psi u v w p q r])
    and finite values (ValueError otherwise)."""
    return _vector(state, "state [x y z phi theta psi u v w p q r]", STATE_DIM)


def _attitude(euler, quaternion, scalar_first: bool) -> np.ndarray:
    """The body-to-world rotation from exactly one of ZYX Euler angles or a quaternion."""
    if (euler is None) == (quaternion is None):
        raise ValueError("give the attitude as exactly one of euler=(phi, theta, psi) or quaternion=")
    if euler is not None:
        phi, theta, psi = _vector(euler, "euler")
        return rotation_from_euler(phi, theta, psi)
    return rotation_from_quaternion(_vector(quaternion, "quaternion", 4), scalar_first)


def rotation_from_euler(phi: float, theta: float, psi: float) -> np.ndarray:
    """R = Rz(psi) Ry(theta) Rx(phi), body to world (eq. 2a with element (3,3) = c_phi c_theta)."""
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    return np.array([[cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
                     [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
                     [-st, ct * sf, ct * cf]])


def rotation_from_quaternion(q: np.ndarray, scalar_first: bool = False) -> np.ndarray:
    """The rotation of a unit quaternion (normalised here; (x, y, z, w) unless ``scalar_first``)."""
    norm = float(np.linalg.norm(q))
    if norm < 1e-9:
        raise ValueError("quaternion must not be zero")
    w, x, y, z = (q if scalar_first else np.roll(q, 1)) / norm
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def euler_from_rotation(rot: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (phi, theta, psi) of a body-to-world rotation, rad."""
    return np.array([np.arctan2(rot[2, 1], rot[2, 2]), -np.arcsin(np.clip(rot[2, 0], -1.0, 1.0)),
                     np.arctan2(rot[1, 0], rot[0, 0])])


def quaternion_from_rotation(rot: np.ndarray, scalar_first: bool = False) -> np.ndarray:
    """A unit quaternion of a rotation ((x, y, z, w) unless ``scalar_first``; w >= 0), by
    Shepperd's method (the largest of the four candidates' denominators)."""
    m = np.asarray(rot, dtype=float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    which = int(np.argmax([trace, m[0, 0], m[1, 1], m[2, 2]]))
    if which == 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif which == 1:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif which == 2:
        s = 2.0 * np.sqrt(1.0 - m[0, 0] + m[1, 1] - m[2, 2])
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 - m[0, 0] - m[1, 1] + m[2, 2])
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    q = np.array([w, x, y, z]) * (1.0 if w >= 0 else -1.0)
    q /= np.linalg.norm(q)
    return q if scalar_first else np.roll(q, -1)
