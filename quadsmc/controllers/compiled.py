"""Compiled forms of the shipped cascades, for the compiled simulation loop (issue 16).

A :class:`CompiledForm` is what :mod:`quadsmc.simulation.compiled` needs to run a controller
inside one Numba loop without returning to Python between steps: an ``njit`` step function,
an ``njit`` applied-input function (SPEC §14.2), the controller's state and constants as
tuples of arrays, and the layout of the signals the step writes. The step functions call the
controllers' own compiled law kernels (:func:`quadsmc.controllers.nn_fismc._fismc_law`,
:func:`quadsmc.controllers.nn_bftsmc._bftsmc_law`, :func:`quadsmc.controllers.cascade._shape_commands`,
the Oustaloup filter of :mod:`quadsmc.controllers.fractional`), so no law is written twice;
what is here is the glue :meth:`Cascade.step` does in Python, step for step in the same
floating-point order, so the results are bit-identical (``tests/test_compiled.py``).

:func:`compiled_form` returns ``None`` for every controller it does not know exactly (a
subclass, an estimate hook overridden, a memory mode other than ``oustaloup``, Caputo
operators): those run on the Python path, unchanged.

The compiled loop calls, with ``kind`` a compile-time constant::

    cascade_step(kind, x, r, dr, ddr, state, const, u, fsig, bsig, halves)   # u (B, 4)
    cascade_applied(kind, u_cmd, u_applied, state, const)

with ``r, dr, ddr`` the reference ``[x, y, z, ψ]`` at the step, shape ``(1 or B, 4)``;
``fsig`` (B, F) and ``bsig`` (B, K) the float and bool signals of :attr:`CompiledForm.signals`
(the halves' written only when ``halves``, i.e. when some are logged).
The halves are chosen by ``kind`` at compile time (Numba overloads) rather than passed as
function values, so the compiled loop is cached on disk (``cache=True``).

Examples
--------
>>> from quadsmc.controllers import make_controller
>>> from quadsmc.model.vehicles import preset
>>> form = compiled_form(make_controller("nn-bftsmc+nn-fismc", preset("labbadi"), 1e-3), 2)
>>> form.signals[:3]
(('att_ref', False, 0, 3), ('att_ref_raw', False, 3, 3), ('tilt_limited', True, 0, 0))
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit, types
from numba.extending import overload

from quadsmc.controllers.antiwindup import saturation_rows
from quadsmc.controllers.cascade import Cascade, _shape_commands
from quadsmc.controllers.errors import tracking_error_row
from quadsmc.controllers.fractional import _backward_difference, _oustaloup_step
from quadsmc.controllers.guards import floor_row
from quadsmc.controllers.nn_bftsmc import NNBFTSMC, _bftsmc_law
from quadsmc.controllers.nn_fismc import NNFISMC, _fismc_law
from quadsmc.controllers.pid import (
    PIDAttitude,
    PIDPosition,
    _nominal_drift,
    _pid_attitude_law,
    _pid_position_law,
)
from quadsmc.model.plant import _unmix_row, rotor_spin_row

__all__ = ["CompiledForm", "compiled_form", "cascade_step", "cascade_applied", "copy_into", "PAPER", "PID",
           "CASCADE_COLUMNS"]


@dataclasses.dataclass
class CompiledForm:
    """A controller the compiled loop can run (see the module text).

    Attributes
    ----------
    kind : int
        Which compiled cascade: :data:`PAPER` or :data:`PID`; :func:`cascade_step` and
        :func:`cascade_applied` pick their halves' kernels by it, at compile time.
    state, const : tuple
        ``(cascade, position half, attitude half)``: arrays the step advances in place, and
        constants.
    signals : tuple of (name, is_bool, column, width)
        In the order the Python path logs them; ``width`` 0 marks a ``(B,)`` signal stored
        in one column.
    n_float, n_bool : int
        Columns of ``fsig`` and ``bsig``.
    """

    kind: int
    state: tuple
    const: tuple
    signals: tuple
    n_float: int
    n_bool: int


#: :attr:`CompiledForm.kind` of ``nn-bftsmc+nn-fismc`` and of ``pid``.
PAPER, PID = 0, 1


def _layout(entries):
    """``(name, is_bool, width)`` → signals with their columns, and the column counts."""
    out, nf, nb = [], 0, 0
    for name, is_bool, width in entries:
        if is_bool:
            out.append((name, True, nb, width))
            nb += max(width, 1)
        else:
            out.append((name, False, nf, width))
            nf += max(width, 1)
    return tuple(out), nf, nb


#: Signals of the cascade itself, then its halves' with their prefixes (the Python order).
_CASCADE_SIGNALS = [("att_ref", False, 3), ("att_ref_raw", False, 3),
                    ("tilt_limited", True, 0), ("u1_div", False, 0), ("u_xy", False, 2)]
#: Float columns of the cascade's own signals; the halves' follow.
CASCADE_COLUMNS = 9
_BFTSMC_SIGNALS = ("e", "de", "S", "Phi", "d_hat")
_FISMC_SIGNALS = ("e", "de", "S", "F_hat", "g_hat", "frac_int", "frac_der")


def compiled_form(ctrl, batch: int):
    """The :class:`CompiledForm` of ``ctrl`` for ``batch`` members, or ``None`` (Python path).

    Known: the cascades ``nn-bftsmc+nn-fismc`` (any gains, anti-windup,
    ``position_every``, feedforward; ``memory = "oustaloup"`` without Caputo) and ``pid``
    (``pid-pos+pid-att``, any gains and anti-windup mode).
    """
    if type(ctrl) is not Cascade:
        return None
    pos, att = ctrl.position, ctrl.attitude
    cs = ctrl.init(batch)
    if type(pos) is NNBFTSMC and type(att) is NNFISMC:
        halves, kind = (_bftsmc_half(pos, cs.pos, batch), _fismc_parts(att, cs.att, batch)), PAPER
    elif (type(pos) is PIDPosition and type(att) is PIDAttitude
          and np.array_equal(pos._P, att._P)):
        # one nominal model evaluation per step serves both halves (same x, same vehicle)
        drift = np.empty((batch, 12))
        halves = _pid_pos_half(pos, cs.pos, batch, drift), _pid_att_half(att, cs.att, batch, drift)
        kind = PID
    else:
        return None
    if halves[1] is None:
        return None
    (pst, pcp, psig), (ast, acp, asig) = halves
    cfg = ctrl.gains
    state = (np.zeros(2, np.int64),                                   # k, started
             np.zeros((batch, 2)), cs.cmd_df, np.zeros((batch, 2)), np.zeros((batch, 2)),
             np.zeros(batch), np.zeros((3, batch, 3)), np.zeros((batch, 3)),
             np.zeros(batch, bool))
    const = (cfg.position_every, float(ctrl.u1_min), float(ctrl.smax), float(cfg.filter_omega),
             float(cfg.filter_zeta), float(pos.dt))
    sig, nf, nb = _layout(_CASCADE_SIGNALS + [("pos." + n, False, 2) for n in psig]
                          + [("att." + n, False, 4) for n in asig])
    return CompiledForm(kind, (state, pst, ast), (const, pcp, acp), sig, nf, nb)


def _bftsmc_half(pos, ps, batch):
    f = np.ascontiguousarray
    state = (ps.W, ps.sat_dir, ps.excess, np.empty((5, batch, 2)))
    const = (pos._G, float(pos.a), pos._P, f(pos.net.centers), pos.net._neg_inv_w,
             float(pos.dt), pos.gains.anti_windup != "off", np.zeros((1, 2)))
    return state, const, _BFTSMC_SIGNALS


def _fismc_parts(att, at, batch):
    kz, ka = _oustaloup_parts(at.frac_z), _oustaloup_parts(at.frac_att)
    if kz is None or ka is None:
        return None
    f = np.ascontiguousarray
    state = (at.V, at.W, kz.s, kz.integer_state, np.zeros(batch), ka.s, ka.integer_state,
             np.zeros(batch * 3), at.u_prev, at.u_now, at.sat_dir, at.excess,
             np.empty((7, batch, 4)))
    kc = np.array([float(att.params.Kp), float(att.params.Cd)]) if att._has_rotors \
        else np.zeros(2)
    const = (att._G, f(att.g_level), att._P, bool(att.feedforward), f(att.net.centers),
             att.net._neg_inv_w, float(att.dt), att.gains.anti_windup != "off",
             kz.has_filter, kz.c, kz.rho, float(kz.direct), kz.m, float(kz.dt),
             bool(att._has_rotors), kc, att._no_ext)
    return state, const, _FISMC_SIGNALS


def _pid_pos_half(pos, ps, batch, drift):
    state = (ps.ie, ps.sat_dir, ps.excess, np.empty((batch, 2)), drift)
    const = (float(pos._P[0, 0]), pos.kp, pos.ki, pos.kd, float(pos.dt), pos._aw)
    return state, const, ("e",)


def _pid_att_half(att, at, batch, drift):
    state = (at.z.ie, at.att.ie, at.sat_dir, at.excess, np.full((batch, 4), np.nan), drift)
    const = (att._P, att._g_level, float(att.q), att.kp, att.ki, att.kd, float(att.dt),
             att._aw)
    return state, const, ("e",)


def _oustaloup_parts(pair):
    """The Oustaloup kernel of a :class:`FractionalPair`, or ``None`` if not that mode."""
    op = pair.integral
    if op.memory != "oustaloup" or op.caputo:
        return None
    return op._kernel


@njit(cache=True, nogil=True, inline="always")
def copy_into(dst, src):
    """``dst[...] = src`` for C-contiguous arrays of one size, element by element. Numba's
    broadcasting assignment would also compile its shape-mismatch message, which is about
    3 s of a cold compile of the loop (docs/speed.md)."""
    d, s = dst.reshape(-1), src.reshape(-1)
    for i in range(d.size):
        d[i] = s[i]


def cascade_step(kind, x, r, dr, ddr, st, cp, u, fsig, bsig, halves):
    """:meth:`Cascade.step` (SPEC §4 steps 1–6) over the compiled halves of ``kind``; callable
    in compiled code only, with ``kind`` a compile-time constant (see :func:`_cascade_step`).
    ``halves``: also write the halves' signals (columns from :data:`CASCADE_COLUMNS` on)."""
    raise TypeError("cascade_step: compiled code only")


def cascade_applied(kind, u_cmd, u_applied, st, cp):
    """:meth:`Cascade.applied` over the compiled halves of ``kind``; compiled code only."""
    raise TypeError("cascade_applied: compiled code only")


@overload(cascade_step)
def _cascade_step(kind, x, r, dr, ddr, st, cp, u, fsig, bsig, halves):
    """The body of :func:`cascade_step` for one ``kind``, in :meth:`Cascade.step`'s order:
    ``thrust`` (u1), ``position`` (u_xy, every n_p steps) with the floored thrust, the tilt
    limit, (9) and the command filter (:func:`_shape_commands`), ``moments`` (u2…u4) on the
    held commands with the reference's ψ_d, then the signals."""
    if not isinstance(kind, types.IntegerLiteral):
        return None
    thrust, position, moments, write = _HALVES[kind.literal_value][:4]

    def impl(kind, x, r, dr, ddr, st, cp, u, fsig, bsig, halves):
        (iarr, cmd_f, cmd_df, uxy_cmd, uxy_lim, u1_div, held, raw, limited), pst, ast = st
        (n_p, u1_min, smax, wn, zeta, pdt), pcp, acp = cp
        B = x.shape[0]
        Br = r.shape[0]
        rz, dz, ddz = np.empty((Br, 1)), np.empty((Br, 1)), np.empty((Br, 1))
        for b in range(Br):
            rz[b, 0], dz[b, 0], ddz[b, 0] = r[b, 2], dr[b, 2], ddr[b, 2]
        u1 = np.empty((B, 1))
        thrust(x, rz, dz, ddz, ast, acp, u1)
        if iarr[0] % n_p == 0:
            for b in range(B):
                u1_div[b] = floor_row(u1[b, 0], u1_min)
            u_xy = np.empty((B, 2))
            position(x, r, dr, ddr, u1_div, pst, pcp, u_xy)
            copy_into(uxy_cmd, u_xy)
            psi = np.empty(B)
            for b in range(B):
                psi[b] = x[b, 5]
            psi_track = np.empty((3, Br))
            for b in range(Br):
                psi_track[0, b], psi_track[1, b], psi_track[2, b] = r[b, 3], dr[b, 3], ddr[b, 3]
            _shape_commands(u_xy, psi, smax, iarr[1] != 0, cmd_f, cmd_df, wn, zeta, pdt,
                            psi_track, held[0], held[1], held[2], raw, limited)
            iarr[1] = 1
            copy_into(uxy_lim, u_xy)
        iarr[0] += 1
        ar, adr, addr = held[0].copy(), held[1].copy(), held[2].copy()
        for b in range(B):
            rb = b if Br > 1 else 0
            ar[b, 2], adr[b, 2], addr[b, 2] = r[rb, 3], dr[rb, 3], ddr[rb, 3]
        u234 = np.empty((B, 3))
        moments(x, ar, adr, addr, ast, acp, u234)
        for b in range(B):
            u[b, 0] = u1[b, 0]
            for i in range(3):
                u[b, 1 + i] = u234[b, i]
                fsig[b, i] = held[0, b, i]
                fsig[b, 3 + i] = raw[b, i]
            bsig[b, 0] = limited[b]
            fsig[b, 6] = u1_div[b]
            fsig[b, 7] = uxy_lim[b, 0]
            fsig[b, 8] = uxy_lim[b, 1]
        if halves:
            write(pst, ast, fsig, CASCADE_COLUMNS)

    return impl


@overload(cascade_applied)
def _cascade_applied(kind, u_cmd, u_applied, st, cp):
    """The body of :func:`cascade_applied`: the attitude half gets ``u``; the position half
    its ``u_xy`` command and the tilt-limited value scaled by applied over divided-by thrust."""
    if not isinstance(kind, types.IntegerLiteral):
        return None
    pos_applied, att_applied = _HALVES[kind.literal_value][4:]

    def impl(kind, u_cmd, u_applied, st, cp):
        (iarr, _, _, uxy_cmd, uxy_lim, u1_div, _, _, _), pst, ast = st
        n_p = cp[0][0]
        att_applied(u_cmd, u_applied, ast, cp[2])
        if (iarr[0] - 1) % n_p == 0:
            B = u_cmd.shape[0]
            lim = np.empty((B, 2))
            for b in range(B):
                ratio = u_applied[b, 0] / u1_div[b]
                lim[b, 0] = uxy_lim[b, 0] * ratio
                lim[b, 1] = uxy_lim[b, 1] * ratio
            pos_applied(uxy_cmd, lim, pst, cp[1])

    return impl


# -- nn-bftsmc + nn-fismc ------------------------------------------------------------------


@njit(cache=True, nogil=True, inline="always")
def _fractional_step(e_in, s, integer_state, prev, has_filter, c, rho, direct, m, dt,
                     integral, derivative):
    """:class:`FractionalPair` ``step`` in Oustaloup mode: the integral D^(σ−1) of ``e_in``
    (flat, member-major) and its backward difference, into ``integral``, ``derivative``
    (B, n)."""
    y = integral.reshape(-1)
    _oustaloup_step(s, c, rho, direct, has_filter, m, dt, integer_state, e_in, y)
    _backward_difference(y, prev, dt, derivative.reshape(-1))


@njit(cache=True, nogil=True)
def _fismc_channels(ch0, x, rr, rdr, rddr, st, cp, u):
    """NN-FISMC's ``_law`` on channels ``ch0 … ch0 + n`` (n = ``u.shape[1]``): errors, the
    conditional anti-windup of the fractional input, the fractional pair, Ω_r, the law."""
    V, W, zs, zi, zp, as_, ai, ap, u_prev, u_now, sat, _, buf = st
    (G, g_level, P, ff, centers, niw, dt, aw, has_filter, c, rho, direct, m, fdt,
     has_rotors, kc, no_ext) = cp
    B, n = u.shape
    e = np.empty((B, n))
    de = np.empty((B, n))
    e_in = np.empty(B * n)
    for b in range(B):
        rb = b if rr.shape[0] > 1 else 0
        drb = b if rdr.shape[0] > 1 else 0
        xb = x[b]
        for col in range(n):
            i = ch0 + col
            e[b, col], de[b, col] = tracking_error_row(xb, 2 + i, rr[rb, col], rdr[drb, col])
            ev = e[b, col]  # conditional anti-windup: no input where it deepens saturation
            e_in[b * n + col] = 0.0 if aw and sat[b, i] * (-ev) > 0.0 else ev
    integral = np.empty((B, n))
    derivative = np.empty((B, n))
    if ch0 == 0:
        _fractional_step(e_in, zs, zi, zp, has_filter, c, rho, direct, m, fdt, integral,
                         derivative)
    else:
        _fractional_step(e_in, as_, ai, ap, has_filter, c, rho, direct, m, fdt, integral,
                         derivative)
    if ff and has_rotors:
        omega_r = np.empty(B)
        w2 = np.empty(4)
        for b in range(B):
            _unmix_row(w2, u_prev[b], kc[0], kc[1])
            for j in range(4):
                w2[j] = np.sqrt(w2[j] if not w2[j] < 0.0 else 0.0)
            omega_r[b] = rotor_spin_row(w2)
    else:
        omega_r = np.zeros(1)
    _fismc_law(ch0, x, e, de, integral, derivative, rddr, G, g_level, P, omega_r, ff, V, W,
               centers, niw, dt, no_ext, no_ext, np.bool_(False), sat, u, u_now, buf)


@njit(cache=True, nogil=True, inline="always")
def _fismc_thrust(x, r, dr, ddr, st, cp, u1):
    _fismc_channels(np.int64(0), x, r, dr, ddr, st, cp, u1)


@njit(cache=True, nogil=True, inline="always")
def _fismc_moments(x, r, dr, ddr, st, cp, u234):
    _fismc_channels(np.int64(1), x, r, dr, ddr, st, cp, u234)
    u_prev, u_now = st[8], st[9]  # NNFISMC.moments: this command becomes the previous one
    tmp = u_prev.copy()
    copy_into(u_prev, u_now)
    copy_into(u_now, tmp)


@njit(cache=True, nogil=True, inline="always")
def _bftsmc_position(x, r, dr, ddr, u1_div, st, cp, u_xy):
    W, sat, _, buf = st
    G, a, P, centers, niw, dt, _, no_ext = cp
    _bftsmc_law(x, r, dr, ddr, u1_div, G, a, P, W, centers, niw, dt, no_ext, np.bool_(False), sat, u_xy,
                buf)


@njit(cache=True, nogil=True, inline="always")
def _paper_signals(pst, ast, fsig, col):
    pbuf, abuf = pst[3], ast[12]
    for b in range(fsig.shape[0]):
        for s in range(5):
            for i in range(2):
                fsig[b, col + 2 * s + i] = pbuf[s, b, i]
        for s in range(7):
            for i in range(4):
                fsig[b, col + 10 + 4 * s + i] = abuf[s, b, i]


@njit(cache=True, nogil=True, inline="always")
def _fismc_applied(u_cmd, u_applied, st, cp):
    if cp[7]:
        saturation_rows(u_cmd, u_applied, st[10], st[11])


@njit(cache=True, nogil=True, inline="always")
def _bftsmc_applied(u_cmd, u_applied, st, cp):
    if cp[6]:
        saturation_rows(u_cmd, u_applied, st[1], st[2])


# -- pid -----------------------------------------------------------------------------------


@njit(cache=True, nogil=True, inline="always")
def _pid_thrust(x, r, dr, ddr, st, cp, u1):
    ie_z, _, sat, exc, e_sig, drift = st
    P, g_level, q, kp, ki, kd, dt, aw = cp
    for b in range(e_sig.shape[0]):
        for i in range(4):
            e_sig[b, i] = np.nan
    _nominal_drift(x, P, drift)  # the step's one evaluation, for both halves
    _pid_attitude_law(np.int64(0), x, r, dr, ddr, drift, P[0, 0], g_level, q, kp, ki, kd, dt, aw, sat,
                      exc, ie_z, u1, e_sig)


@njit(cache=True, nogil=True, inline="always")
def _pid_moments(x, r, dr, ddr, st, cp, u234):
    _, ie_a, sat, exc, e_sig, drift = st
    P, g_level, q, kp, ki, kd, dt, aw = cp
    _pid_attitude_law(np.int64(1), x, r, dr, ddr, drift, P[0, 0], g_level, q, kp, ki, kd, dt, aw, sat,
                      exc, ie_a, u234, e_sig)


@njit(cache=True, nogil=True, inline="always")
def _pid_position(x, r, dr, ddr, u1_div, st, cp, u_xy):
    ie, sat, exc, e_sig, drift = st
    m, kp, ki, kd, dt, aw = cp
    _pid_position_law(x, r, dr, ddr, u1_div, drift, m, kp, ki, kd, dt, aw, sat, exc, ie, u_xy,
                      e_sig)


@njit(cache=True, nogil=True, inline="always")
def _pid_signals(pst, ast, fsig, col):
    pe, ae = pst[3], ast[4]
    for b in range(fsig.shape[0]):
        fsig[b, col] = pe[b, 0]
        fsig[b, col + 1] = pe[b, 1]
        for i in range(4):
            fsig[b, col + 2 + i] = ae[b, i]


@njit(cache=True, nogil=True, inline="always")
def _pid_pos_applied(u_cmd, u_applied, st, cp):
    if cp[5] != 0:
        saturation_rows(u_cmd, u_applied, st[1], st[2])


@njit(cache=True, nogil=True, inline="always")
def _pid_att_applied(u_cmd, u_applied, st, cp):
    if cp[7] != 0:
        saturation_rows(u_cmd, u_applied, st[2], st[3])


# -- the halves of each kind: thrust, position, moments, signals, and their applied inputs --

_HALVES = {
    PAPER: (_fismc_thrust, _bftsmc_position, _fismc_moments, _paper_signals, _bftsmc_applied,
            _fismc_applied),
    PID: (_pid_thrust, _pid_position, _pid_moments, _pid_signals, _pid_pos_applied,
          _pid_att_applied),
}
