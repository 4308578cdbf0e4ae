"""Angle set-points from the virtual controls: eqs. (11)-(13), solved exactly.

Compiled (scalars in, scalars out) so that the agent's reference step and its compiled step
(:mod:`.cascade`) run the same code: called from Python they cost less than the pure-Python
arithmetic did, and the results are the same bit for bit (libm's sin, cos and asin either way).
"""

from __future__ import annotations

import math

from . import jit


@jit
def virtual_from_attitude(phi: float, theta: float, psi: float) -> tuple[float, float]:
    """(u_x, u_y) of eqs. (11a)-(11b) realised by the attitude (phi, theta, psi)."""
    cf, sf, st = math.cos(phi), math.sin(phi), math.sin(theta)  # scalars: libm, not NumPy's ufuncs
    cp, sp = math.cos(psi), math.sin(psi)
    return cf * cp * st + sf * sp, cf * sp * st - cp * sf


@jit
def attitude_setpoint(u_x: float, u_y: float, psi: float) -> tuple[float, float]:
    """(phi_d, theta_d) in rad such that (11a)-(11b) hold for the given yaw psi.

    (11a) u_x = c_phi c_psi s_theta + s_phi s_psi,  (11b) u_y = c_phi s_psi s_theta - c_psi s_phi.
    With a = c_phi s_theta and b = s_phi these are a rotation of (a, b):
    a = c_psi u_x + s_psi u_y, b = s_psi u_x - c_psi u_y, hence

        phi_d = asin(s_psi u_x - c_psi u_y),   theta_d = asin((c_psi u_x + s_psi u_y) / c_phi_d).

    At psi = 0 this is theta_d = asin(u_x / c_phi_d) (eq. 12 as printed) and phi_d = -asin(u_y);
    the paper's (13) prints +asin(u_y), which drives a +y reference to -y (docs/design.md).
    """
    cp, sp = math.cos(psi), math.sin(psi)
    phi = math.asin(_clip1(sp * u_x - cp * u_y))
    theta = math.asin(_clip1((cp * u_x + sp * u_y) / math.cos(phi)))
    return phi, theta


@jit
def _clip1(x) -> float:
    """np.clip(x, -1, 1) for a scalar (NaN stays NaN), as a Python float."""
    x = float(x)
    return x if -1.0 <= x <= 1.0 or x != x else (1.0 if x > 1.0 else -1.0)


@jit
def from_hover_units(u_x: float, u_y: float, hover: float, thrust: float, bound: float) -> tuple[float, float]:
    """Thrust compensation: the virtual controls u = u_n f_h / f_t(k) of the x-y MPC's decision
    u_n in hover-thrust units (f_h = m g the hover thrust), each within |u| <= ``bound``."""
    scale = hover / thrust
    return min(max(u_x * scale, -bound), bound), min(max(u_y * scale, -bound), bound)
