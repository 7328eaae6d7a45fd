"""The compiled environment step: one control step of SPEC §12 for every member of a batch.

:func:`env_step` is the body of :func:`quadsmc.simulation.compiled.run_chunk`'s loop for one
control step, in the same floating-point order (the plant is
:func:`quadsmc.model.plant._native_step`, the controller's step its compiled kernel, the
divergence check :func:`~quadsmc.simulation.compiled.divergence_code`), except that every
member has its own clock: members start episodes at different times under autoreset, so
each reads its own reference row, disturbance row, delay line and noise row, and the
controller steps member by member on one-member views of its records.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from quadsmc.controllers.compiled import copy_into, law_applied, law_step
from quadsmc.controllers.learned import policy_features
from quadsmc.envs.reward import reward_rows
from quadsmc.model.plant import _mix, _native_step
from quadsmc.simulation.compiled import divergence_code

__all__ = ["ROTORS", "RATES", "RESIDUAL", "env_step", "finish_rows", "measure", "observe",
           "observe_rows", "no_step", "start_member", "OBS_BOUND"]

#: Action modes (:mod:`quadsmc.envs.spaces`).
ROTORS, RATES, RESIDUAL = 0, 1, 2
#: Bound of every observation entry (entries beyond are clipped to it).
OBS_BOUND = 1e6


@njit(cache=True, nogil=True)
def measure(b, x, xm, delay_buf, delay_i, nbuf, n_ptr, noise_std, noisy):
    """What the controller and the policy of member ``b`` see at its next control step: the
    state ``τ`` plant steps old (the delay line) plus that step's sensor noise row."""
    tau = delay_buf.shape[1] - 1
    read = max(delay_i[b] - tau, 0) % (tau + 1)
    for i in range(12):
        v = delay_buf[b, read, i] if tau > 0 else x[b, i]
        xm[b, i] = v + nbuf[b, n_ptr[b], i] * noise_std[i] if noisy else v
    if noisy:
        n_ptr[b] += 1


@njit(cache=True, nogil=True)
def euler_rates(phi, theta, p, q, r):
    """Euler rates ``(φ̇, θ̇, ψ̇)`` of body rates (the inverse of :func:`body_rates`)."""
    sf, cf, ct = np.sin(phi), np.cos(phi), np.cos(theta)
    dpsi = (sf * q + cf * r) / ct
    return p + np.sin(theta) * dpsi, cf * q - sf * r, dpsi


@njit(cache=True, nogil=True)
def observe(b, xm, k, ref_r, ref_dr, ref_ddr, prev, est, est_cols, fsig, obs):
    """Observation of member ``b`` (layout in :mod:`quadsmc.envs.spaces`) from its measured
    state ``xm[b]`` and its reference at step ``k[b]``: the features of the learned residual
    (:func:`quadsmc.controllers.learned.policy_features`), then the previous action and the
    estimates; non-finite entries read 0 and the
    rest are clipped to ±:data:`OBS_BOUND` so that the observation stays in its space."""
    o = obs[b]
    policy_features(xm, b, ref_r, ref_dr, ref_ddr, k[b], o)
    na = prev.shape[1]
    for i in range(na):
        o[15 + i] = prev[b, i]
    if est:
        for i in range(est_cols.shape[0]):
            o[15 + na + i] = fsig[b, est_cols[i]]
    for i in range(o.shape[0]):
        v = o[i]
        o[i] = 0.0 if not np.isfinite(v) else min(max(v, -OBS_BOUND), OBS_BOUND)


@njit(cache=True, nogil=True)
def observe_rows(active, xm, k, ref_r, ref_dr, ref_ddr, prev, est, est_cols, fsig, obs):
    """:func:`observe` for every active member."""
    for b in range(xm.shape[0]):
        if active[b]:
            observe(b, xm, k, ref_r, ref_dr, ref_ddr, prev, est, est_cols, fsig, obs)


@njit(cache=True, nogil=True)
def finish_rows(active, x, xm, k, ref_r, ref_dr, ref_ddr, u_app, action, prev, code, scale,
                u_hover, w, dt, reward, est, est_cols, fsig, obs):
    """What follows :func:`env_step` for the active members: their reward
    (:func:`~quadsmc.envs.reward.reward_rows`, against the previous action), the action
    kept as the previous one, then their observation (:func:`observe_rows`)."""
    reward_rows(active, x, k, ref_r, ref_dr, u_app, action, prev, code, scale, u_hover, w, dt,
                reward)
    for b in range(x.shape[0]):
        if active[b]:
            for i in range(prev.shape[1]):
                prev[b, i] = action[b, i]
    observe_rows(active, xm, k, ref_r, ref_dr, ref_ddr, prev, est, est_cols, fsig, obs)


@njit(cache=True, nogil=True)
def _row_from(dst, b, src, j):
    """``dst[b] = src[j]`` (``src[0]`` when ``src`` has one row, shared by all); nothing when
    ``dst`` has no rows."""
    if dst.shape[0] > 0:
        copy_into(dst[b], src[j if src.shape[0] > 1 else 0])


@njit(cache=True, nogil=True)
def start_member(b, j, KC, KC_run, G, G_run, M, M_run, lim, lim_run, P, P_run, P_post,
                 P_post_run, acc, acc_run, acc_post, acc_post_run, omega, omega0, x, x0,
                 delay_buf, delay_i, k, prev, code):
    """Member ``b`` at the start of the run that is row ``j`` of a set-up's plant record
    (``*_run``): its plant rows, rotor speeds ``omega0``, state ``x0`` (the whole delay line
    too), clock, previous action and divergence code."""
    _row_from(KC, b, KC_run, j)
    _row_from(G, b, G_run, j)
    _row_from(M, b, M_run, j)
    _row_from(lim, b, lim_run, j)
    _row_from(P, b, P_run, j)
    _row_from(P_post, b, P_post_run, j)
    _row_from(acc, b, acc_run, j)
    _row_from(acc_post, b, acc_post_run, j)
    for i in range(omega.shape[1]):
        omega[b, i] = omega0[i]
    for i in range(x.shape[1]):
        x[b, i] = x0[i]
        for r in range(delay_buf.shape[1]):
            delay_buf[b, r, i] = x0[i]
    for i in range(prev.shape[1]):
        prev[b, i] = 0.0
    delay_i[b] = 0
    k[b] = 0
    code[b] = 0


@njit(cache=True, nogil=True)
def no_step(t, x, r, dr, ddr, gains, state, u, fsig, bsig, fc, bc):
    """The step of the absent controller of the ``rotors`` and ``rates`` modes (never
    called: they compute their command from the action)."""


@njit(cache=True, nogil=True)
def _command(mode, b, xm, action, scale, w_lo, w_hi, KC0, rate_gain, rate_max, inertia, u):
    """The command ``u[b]`` of a rotor-speed or thrust-and-rates action (:mod:`quadsmc.envs.spaces`)."""
    if mode == ROTORS:
        w0 = w_lo + 0.5 * (action[b, 0] + 1.0) * (w_hi - w_lo)
        w1 = w_lo + 0.5 * (action[b, 1] + 1.0) * (w_hi - w_lo)
        w2 = w_lo + 0.5 * (action[b, 2] + 1.0) * (w_hi - w_lo)
        w3 = w_lo + 0.5 * (action[b, 3] + 1.0) * (w_hi - w_lo)
        u[b, 0], u[b, 1], u[b, 2], u[b, 3] = _mix(w0 * w0, w1 * w1, w2 * w2, w3 * w3, KC0[0],
                                                  KC0[1])
    else:
        u[b, 0] = 0.5 * (action[b, 0] + 1.0) * scale[0]
        phi, theta = xm[b, 3], xm[b, 4]
        e = euler_rates(phi, theta, action[b, 1] * rate_max, action[b, 2] * rate_max,
                        action[b, 3] * rate_max)
        for i in range(3):  # P loop on the rates, through the nominal input gains
            u[b, 1 + i] = inertia[i] * rate_gain * (e[i] - xm[b, 9 + i])


@njit(cache=True, nogil=True)
def env_step(mode, action, active, k, t, n_sub, dt, x, xm, omega, plant, dbuf, d0, dzero,
             ref_r, ref_dr, ref_ddr, bound, gl, sl, fsig, bsig, scale, w_lo, w_hi, KC0,
             rate_gain, rate_max, inertia, delay_buf, delay_i, nbuf, n_ptr, noise_std, noisy,
             u_cmd, u_app, u_alloc, code):
    """One control step of every ``active`` member (module docstring).

    ``plant`` is :meth:`NativePlant.compiled`'s tuple with one row per member; ``dbuf``
    (B, L, s, 6) each member's stage-time disturbances from plant step ``d0[b]`` on, or
    empty when the task has none (``dzero`` (s, 1, 6), zeros, then serves every step).
    ``gl``, ``sl``: the controller's one-member records (residual mode). Writes ``u_cmd``,
    ``u_app``, ``u_alloc`` and the divergence ``code`` of SPEC §11 (a diverged member is
    frozen for the rest of the step, as the simulation loop freezes it); advances ``x``,
    ``omega``, ``k`` and the measurement ``xm`` of each active member's next step. The
    inactive members' rows are left for the caller to reset.
    """
    KC, G, M, lim, ideal, priority, A, bw, c, faults = plant
    P_pre, P_post, t_pay, eff, t_loss, acc_pre, acc_post = faults
    B = x.shape[0]
    s = dzero.shape[0]
    n = ref_r.shape[0] - 1
    tau = delay_buf.shape[1] - 1
    has_d = dbuf.shape[1] > 0
    pos_ref = np.empty((B, 4))
    first = -1
    for b in range(B):
        code[b] = 0
        if not active[b]:
            continue
        if first < 0:
            first = b
        kb = k[b]
        if mode == RESIDUAL:
            law_step(t[kb], xm[b:b + 1], ref_r[kb:kb + 1], ref_dr[kb:kb + 1],
                     ref_ddr[kb:kb + 1], gl[b], sl[b], u_cmd[b:b + 1], fsig[b:b + 1],
                     bsig[b:b + 1], 0, 0)
            for i in range(4):
                u_cmd[b, i] += action[b, i] * scale[i]
        else:
            _command(mode, b, xm, action, scale, w_lo, w_hi, KC0, rate_gain, rate_max,
                     inertia, u_cmd)
        for i in range(4):
            pos_ref[b, i] = ref_r[min(kb + 1, n), i]
    if first < 0:
        return
    d = np.empty((s, B if has_d else 1, 6))
    omega_r, inf, sat = np.empty(B), np.empty(B, np.bool_), np.empty(B, np.bool_)
    rsat = np.empty((B, 4), np.bool_)
    switches = t_pay < np.inf or eff.shape[0] > 0
    for j in range(n_sub):
        # The fault switches read the clock: one batch call when every active member is on
        # the same side of them (always, without faults), else one call per member.
        t0 = t[k[first]] + j * dt
        same = True
        for b in range(B):
            if switches and active[b]:
                tb = t[k[b]] + j * dt
                same = same and ((tb >= t_pay) == (t0 >= t_pay))
                if eff.shape[0] > 0:
                    same = same and ((tb >= t_loss) == (t0 >= t_loss))
        if has_d:
            for b in range(B):
                row = k[b] * n_sub + j - d0[b] if active[b] else 0
                for q in range(s):
                    for i in range(6):
                        d[q, b, i] = dbuf[b, row, q, i]
        else:
            copy_into(d, dzero)
        if same:
            x_new = _native_step(t0, x, u_cmd, omega, d, KC, G, M, lim, ideal, priority, A, bw,
                                 c, dt, faults, u_app, u_alloc, omega_r, inf, sat, rsat)[0]
        else:
            x_new = np.empty_like(x)
            db = np.empty((s, 1, 6))
            for b in range(B):
                if not active[b]:
                    continue
                for q in range(s):
                    for i in range(6):
                        db[q, 0, i] = d[q, b if has_d else 0, i]
                fb = (P_pre[b:b + 1], P_post[b:b + 1], t_pay, eff, t_loss,
                      acc_pre[b:b + 1] if acc_pre.shape[0] > 1 else acc_pre,
                      acc_post[b:b + 1] if acc_post.shape[0] > 1 else acc_post)
                xb = _native_step(t[k[b]] + j * dt, x[b:b + 1], u_cmd[b:b + 1],
                                  omega[b:b + 1], db, KC[b:b + 1], G[b:b + 1], M[b:b + 1],
                                  lim[b:b + 1], ideal, priority, A, bw, c, dt, fb,
                                  u_app[b:b + 1], u_alloc[b:b + 1], omega_r[b:b + 1],
                                  inf[b:b + 1], sat[b:b + 1], rsat[b:b + 1])[0]
                copy_into(x_new[b], xb[0])
        for b in range(B):
            if not active[b]:
                continue
            if code[b] == 0:
                code[b] = divergence_code(x_new, b, u_app, pos_ref, b, bound)
            if code[b] == 0:  # else frozen at its last state, as the simulation loop freezes it
                for i in range(x.shape[1]):
                    x[b, i] = x_new[b, i]
            if tau > 0:
                delay_i[b] += 1
                w = delay_i[b] % (tau + 1)
                for i in range(12):
                    delay_buf[b, w, i] = x[b, i]
    for b in range(B):
        if not active[b]:
            continue
        if mode == RESIDUAL:
            law_applied(gl[b], sl[b], u_cmd[b:b + 1], u_alloc[b:b + 1])
        k[b] += 1
        measure(b, x, xm, delay_buf, delay_i, nbuf, n_ptr, noise_std, noisy)
