"""Compiled assembly of the altitude MPC's QP (:meth:`AltitudeMPC.update
<swarmpc.control.altitude.AltitudeMPC.update>`): free response, cost (9) and rows (10f-h) in one call."""

from __future__ import annotations

import math

from collections import namedtuple

import numpy as np
from . import jit

from .prediction import _free_response
from .packed import item, mat, vec
from .tracking import axis_terms_into


AltitudeConstants = namedtuple("AltitudeConstants", (
    "gamma", "fr_ts", "fr_steps", "fr_v_prev", "fr_v_meas", "fr_p_prev", "fr_p_meas", "fr_gamma_p",  # free response
    "sp", "sv", "gram", "q1", "q2", "r", "cum", "terminal",  # prediction (7), cost (9), input rows, (10g-h) asked
    "lb", "ub", "eq_terminal", "eq_rows", "soft_w"))  # what the solves take
"""The altitude MPC's constants by name (:func:`altitude_constants` unpacks them from :mod:`.packed`)."""


@jit
def altitude_constants(f, i, lay):
    """:attr:`AltitudeMPC._consts <swarmpc.control.altitude.AltitudeMPC>` unpacked (:mod:`.packed`):
    gamma, the free response's constants, sp, sv, the Gram matrix, q1, q2, r, the input rows,
    whether the terminal rows are asked for; then what the solves take: the move bounds (10e),
    the equality flags with and without the terminal rows (as ints) and the soft terminal weight."""
    return AltitudeConstants(item(f, lay, 0), item(f, lay, 1), vec(f, lay, 2), vec(f, lay, 3), vec(f, lay, 4),
                             vec(f, lay, 5), vec(f, lay, 6), vec(f, lay, 7), mat(f, lay, 8), mat(f, lay, 9),
                             mat(f, lay, 10), item(f, lay, 11), item(f, lay, 12), item(f, lay, 13), mat(f, lay, 14),
                             item(i, lay, 15) != 0, vec(f, lay, 16), vec(f, lay, 17), vec(i, lay, 18),
                             vec(i, lay, 19), item(f, lay, 20))


@jit
def adaptive_gain(scale, phi, theta):
    """B_k of (7), -(Ts/m) cos(phi) cos(theta) at the measured roll and pitch (``scale`` = -Ts/m)."""
    return scale * math.cos(phi) * math.cos(theta)


@jit
def clipped_thrust(thrust_prev, move, lower, upper):
    """f_t(k) = f_t(k-1) + Δf_t(k) within the thrust bounds (10f), N."""
    return min(max(thrust_prev + move, lower), upper)


@jit
def altitude_qp(z, z_rate, thrust_prev, beta, z_ref, z_rate_ref, low, up, consts,
                hess, lin, a, lower, upper, p_free, v_free, err_end):
    """The altitude QP (8)-(10) in one call: the free response G of (7) (all moves zero) into
    ``p_free``/``v_free`` (Hp,), the cost (9) into ``hess`` (Hc, Hc) and ``lin`` (Hc,) (zeroed here), the
    rows (10f) u(k+i) - u(k-1) within [low, up] and, when ``terminal``, e_z(Hp) = 0 and
    ė_z(Hp) = 0 (10g-h) into ``a``, ``lower``, ``upper``; the terminal errors of the free response
    into ``err_end`` (2,). ``consts``: the MPC's constants, :class:`~.packed.Packed` (its ``args``)
    in the order :func:`altitude_constants` unpacks them."""
    c = altitude_constants(*consts)
    (gamma, fr_ts, fr_steps, fr_v_prev, fr_v_meas, fr_p_prev, fr_p_meas, fr_gamma_p, sp, sv, gram, q1, q2, r, cum,
     terminal) = (c.gamma, c.fr_ts, c.fr_steps, c.fr_v_prev, c.fr_v_meas, c.fr_p_prev, c.fr_p_meas, c.fr_gamma_p,
                  c.sp, c.sv, c.gram, c.q1, c.q2, c.r, c.cum, c.terminal)
    hp, hc = sp.shape
    hess[:, :] = 0.0
    lin[:] = 0.0
    p, v = _free_response(z, z_rate, thrust_prev, thrust_prev, beta, gamma, fr_ts, fr_steps, fr_v_prev,
                          fr_v_meas, fr_p_prev, fr_p_meas, fr_gamma_p)
    err_p = np.empty(hp)
    err_v = np.empty(hp)
    for i in range(hp):
        p_free[i] = p[i]
        v_free[i] = v[i]
        err_p[i] = p[i] - z_ref[i]
        err_v[i] = v[i] - z_rate_ref[i]
    axis_terms_into(beta, sp, sv, gram, r, err_p, err_v, q1, q2, hess, lin, 0)
    for i in range(hc):
        for j in range(hc):
            a[i, j] = cum[i, j]
        lower[i] = low
        upper[i] = up
    err_end[0], err_end[1] = err_p[hp - 1], err_v[hp - 1]
    if terminal:
        for j in range(hc):
            a[hc, j] = beta * sp[hp - 1, j]
            a[hc + 1, j] = beta * sv[hp - 1, j]
        lower[hc] = upper[hc] = -err_p[hp - 1]
        lower[hc + 1] = upper[hc + 1] = -err_v[hp - 1]



@jit
def soften_terminal(beta, sp, sv, err_end, soft_w, hess, lin):
    """The terminal rows (10g-h) as a penalty instead, added into ``hess`` and ``lin``:
    soft_w/2 (e_z(Hp)^2 + ė_z(Hp)^2) in the moves, i.e. H += w (g_p g_p^T + g_v g_v^T),
    f += w (g_p e_p + g_v e_v) with g = beta (Sp, Sv)[Hp] and ``err_end`` the free response's
    terminal errors (``soft_w`` = 2 x terminal_soft_weight)."""
    hp, hc = sp.shape
    for i in range(hc):
        gp_i, gv_i = beta * sp[hp - 1, i], beta * sv[hp - 1, i]
        for j in range(hc):
            hess[i, j] = hess[i, j] + soft_w * (gp_i * (beta * sp[hp - 1, j]) + gv_i * (beta * sv[hp - 1, j]))
        lin[i] = lin[i] + soft_w * (gp_i * err_end[0] + gv_i * err_end[1])


@jit
def scratch_size(hc, hp):
    """Floats of :func:`scratch_views`' buffer."""
    return hc * hc + hc + (hc + 2) * hc + 2 * (hc + 2) + 2 * hp + 2


@jit
def scratch_views(buf, hc, hp):
    """:func:`altitude_qp`'s outputs as views of one buffer (one argument instead of eight for a
    compiled call): hess (Hc, Hc), lin (Hc,), a (Hc + 2, Hc), lower, upper (Hc + 2,), p_free,
    v_free (Hp,), err_end (2,)."""
    o = 0
    hess = buf[o:o + hc * hc].reshape((hc, hc))
    o += hc * hc
    lin = buf[o:o + hc]
    o += hc
    a = buf[o:o + (hc + 2) * hc].reshape((hc + 2, hc))
    o += (hc + 2) * hc
    lower = buf[o:o + hc + 2]
    o += hc + 2
    upper = buf[o:o + hc + 2]
    o += hc + 2
    p_free = buf[o:o + hp]
    o += hp
    v_free = buf[o:o + hp]
    o += hp
    return hess, lin, a, lower, upper, p_free, v_free, buf[o:o + 2]
