"""Names of the 12 plant states, defined once.

The state vector of the "real" quadcopter (paper, Sec. II) is

    [x y z phi theta psi u v w p q r]

with position in the inertial NED frame {I} (m), Euler angles roll/pitch/yaw (rad),
body-frame linear velocity (m/s) and body-frame angular rate (rad/s).
Use these names and slices, never a bare ``state[7]``.
"""

from __future__ import annotations

from enum import IntEnum

STATE_DIM = 12


class S(IntEnum):
    """Index of each plant state in the 12-vector."""

    X = 0
    Y = 1
    Z = 2
    PHI = 3
    THETA = 4
    PSI = 5
    U = 6
    V = 7
    W = 8
    P = 9
    Q = 10
    R = 11


POS = slice(S.X, S.Z + 1)  #: inertial position [x y z], m
ANG = slice(S.PHI, S.PSI + 1)  #: Euler angles [phi theta psi], rad
VEL_B = slice(S.U, S.W + 1)  #: body velocity [u v w], m/s
RATE_B = slice(S.P, S.R + 1)  #: body angular rate [p q r], rad/s

STATE_NAMES: tuple[str, ...] = tuple(s.name.lower() for s in S)
