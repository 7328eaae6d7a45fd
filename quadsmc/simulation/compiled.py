"""The compiled simulation loop: SPEC §12's loop inside one Numba function.

When the controller has a compiled form (:func:`quadsmc.controllers.compiled.compiled_form`)
and the plant one too (:meth:`quadsmc.model.plant.Plant.compiled`: the SPEC §2 model with
rotor data, or RotorPy's vehicle on the compiled engine,
:class:`quadsmc.plants.rotorpy.RotorPyPlant`), :func:`quadsmc.simulation.loop.simulate` runs
the control steps here in chunks of at most one simulated second (so progress callbacks and
Ctrl-C still work between chunks): measurement (delay line, pre-drawn sensor noise), the
controller's compiled step, ``control_every`` plant steps (the plant record's kernel through
:func:`quadsmc.model.plant.plant_step`, as a law's kernels are found through its records),
the divergence check of SPEC §11 and the freeze, the applied input of SPEC §14.2, the
estimator truth of SPEC §14.3 and the logs. The order of every floating-point operation is
that of the Python loop, so the results are bit-identical (``tests/test_compiled.py``).
``QUADSMC_COMPILED=0`` in the environment forces the Python loop.
"""

from __future__ import annotations

import os

import numpy as np
from numba import njit, typeof, types
from numba.extending import overload

from quadsmc.controllers.compiled import copy_into, law_applied, law_step
from quadsmc.model.plant import _compiled_plant, plant_signals, plant_step
from quadsmc.model.truth import _truth_rows

__all__ = ["ENV_COMPILED", "ENV_THREADS", "compiled_enabled", "default_threads", "threads_for", "member_slices",
           "divergence_code", "run_chunk"]

#: Environment switch: ``0`` (or ``false``, ``no``, ``off``) forces the Python loop.
ENV_COMPILED = "QUADSMC_COMPILED"
#: Environment switch: how many threads the compiled loop splits a batch over.
ENV_THREADS = "QUADSMC_THREADS"


def compiled_enabled() -> bool:
    """False when :data:`ENV_COMPILED` says ``0``/``false``/``no``/``off``."""
    return os.environ.get(ENV_COMPILED, "1").strip().lower() not in ("0", "false", "no", "off")


def default_threads() -> int:
    """Threads of the compiled loop: ``QUADSMC_THREADS`` if set, else 1 inside a Dask worker
    (a campaign already runs one worker per core), else every core this process may use.

    Raises
    ------
    ValueError
        When ``QUADSMC_THREADS`` is not an integer >= 1.
    """
    raw = os.environ.get(ENV_THREADS, "").strip()
    if raw:
        try:
            n = int(raw)
        except ValueError:
            n = 0
        if n < 1:
            raise ValueError(f"{ENV_THREADS} = {raw!r}: expected an integer >= 1")
        return n
    try:
        from distributed import get_worker

        get_worker()
        return 1
    except (ImportError, ValueError):
        pass
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def threads_for(batch: int, threads: int | None = None) -> int:
    """Threads for a batch of ``batch`` members: ``threads`` (default :func:`default_threads`),
    at most one per member."""
    n = default_threads() if threads is None else threads
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise ValueError(f"threads = {n!r}: expected an integer >= 1")
    return int(min(n, batch))


def member_slices(batch: int, parts: int) -> list[tuple[int, int]]:
    """The ``(lo, hi)`` member ranges of ``parts`` contiguous, nearly equal slices of a batch:
    how the compiled loop (and the vector environment's step) hands members to threads.

    Examples
    --------
    >>> member_slices(5, 2)
    [(0, 2), (2, 5)]
    """
    edges = np.linspace(0, batch, parts + 1).round().astype(int)
    return [(int(lo), int(hi)) for lo, hi in zip(edges[:-1], edges[1:])]


@njit(cache=True, nogil=True)
def divergence_code(x, b, u, r, rb, bound):
    """SPEC §11 divergence code of member ``b`` (state ``x[b]``, input ``u[b]``, position
    reference ``r[rb, :3]``): 0 none, 1 non-finite, 2 tilt, 3 position."""
    c = 0
    err2 = 0.0
    for i in range(3):
        d = x[b, i] - r[rb, i]
        err2 += d * d
    if err2 > bound * bound:
        c = 3
    if abs(x[b, 3]) > np.pi / 2 or abs(x[b, 4]) > np.pi / 2:
        c = 2
    finite = np.isfinite(err2)
    for i in range(x.shape[1]):
        finite = finite and np.isfinite(x[b, i])
    for i in range(u.shape[1]):
        finite = finite and np.isfinite(u[b, i])
    if not finite:
        c = 1
    return c


def plant_truth(plant, x, u_app, aux, P0, F, g, D, f, fxy):
    """The estimator truth of SPEC §14.3 of the step a plant record just took (``aux`` from
    its step), into the rows ``F, g, D, f, fxy`` (B, ·); NaN on a plant that is not the
    SPEC §2 model. Compiled code only."""
    raise TypeError("plant_truth: compiled code only")


@overload(plant_truth, inline="always")
def _plant_truth(plant, x, u_app, aux, P0, F, g, D, f, fxy):
    kernels = _compiled_plant(plant)
    if kernels is None:
        return None
    if kernels.truth:
        def impl(plant, x, u_app, aux, P0, F, g, D, f, fxy):
            P, d, omega_r = aux
            _truth_rows(x, u_app, omega_r, d[0], P, P0, F, g, D, f, fxy)
    else:
        def impl(plant, x, u_app, aux, P0, F, g, D, f, fxy):
            for a in (F, g, D, f, fxy):
                for b in range(a.shape[0]):
                    for i in range(a.shape[1]):
                        a[b, i] = np.nan
    return impl


def _run_py(gains, state, args):
    """Control steps ``k0 … k1 − 1`` of :func:`quadsmc.simulation.loop.simulate` for one slice
    of the batch (all of it, or one thread's members).

    ``gains``, ``state``: the controller's records (:class:`CompiledForm`); the loop is
    compiled once per record types, i.e. per law or pairing and plant. ``args``: the tuple
    ``(k0, k1, n_sub, dt, t, plant, d, x, X, U, Ucmd, infeasible, saturated, code,
    diverged_at, frozen, ref_r, ref_dr, ref_ddr, bound, noise, noise_std, delay_buf, delay_i,
    fsig, bsig, fcols, bcols, flog, blog, plant_f, plant_b, plant_sig, truth, has_truth, P0,
    may_stop)``. Every array is member-major (members first): the logs ``X`` (B, N+1, 12),
    ``U``, ``Ucmd`` (B, N, 4), ``flog``, ``blog``, ``truth`` (B, N, ·), the references
    (1 or B, N+1, 4), ``noise`` (B, steps of the chunk or 0, 12), ``delay_buf`` (B, τ+1, 12),
    so a thread's members are one contiguous block of each. ``plant_sig``: whether the
    plant's signals are logged.

    Returns ``(k, x, stopped, all_frozen)``: the next step, the state, whether the loop
    stopped because every member had diverged (only when ``may_stop``; the rest of ``X`` then
    holds the last state), and the first step at whose end every member was frozen (−1:
    none), which a caller running several slices combines.
    """
    cs, cp = state, gains
    (k0, k1, n_sub, dt, t, plant, d, x, X, U, Ucmd, infeasible, saturated, code,
     diverged_at, frozen, ref_r, ref_dr, ref_ddr, bound, noise, noise_std, delay_buf, delay_i,
     fsig, bsig, fcols, bcols, flog, blog, plant_f, plant_b, plant_sig, truth, has_truth, P0,
     may_stop) = args
    B = x.shape[0]
    N = Ucmd.shape[1]
    Br = ref_r.shape[0]
    tau = delay_buf.shape[1] - 1
    u_cmd = np.empty((B, 4))
    u_app = np.empty((B, 4))
    u_alloc = np.empty((B, 4))
    inf = np.empty(B, np.bool_)
    sat = np.empty(B, np.bool_)
    xm = np.empty((B, 12))
    r, dr, ddr, pos_ref = (np.empty((Br, 4)), np.empty((Br, 4)), np.empty((Br, 4)),
                           np.empty((Br, 4)))
    tr = (np.empty((B, 4)), np.empty((B, 4)), np.empty((B, 2)), np.empty((B, 4)),
          np.empty((B, 2)))
    any_frozen = False
    for b in range(B):
        any_frozen = any_frozen or frozen[b]
    first = -1
    for k in range(k0, k1):
        tk = t[k]
        read = max(delay_i[0] - tau, 0) % (tau + 1)
        for b in range(B):
            for i in range(12):
                v = delay_buf[b, read, i] if tau > 0 else x[b, i]
                xm[b, i] = v + noise[b, k - k0, i] * noise_std[i] if noise.shape[1] > 0 else v
        for b in range(Br):
            for i in range(4):
                r[b, i], dr[b, i], ddr[b, i] = ref_r[b, k, i], ref_dr[b, k, i], ref_ddr[b, k, i]
                pos_ref[b, i] = ref_r[b, min(k + 1, N), i]
        law_step(tk, xm, r, dr, ddr, cp, cs, u_cmd, fsig, bsig, 0, 0)
        for j in range(n_sub):
            x_new, aux = plant_step(plant, tk + j * dt, x, u_cmd, d[(k - k0) * n_sub + j],
                                    frozen, u_app, u_alloc, inf, sat)
            if has_truth and j == 0:
                plant_truth(plant, x, u_app, aux, P0, tr[0], tr[1], tr[2], tr[3], tr[4])
                for q in range(5):
                    for b in range(B):
                        for i in range(tr[q].shape[1]):
                            truth[q][b, k, i] = tr[q][b, i]
            for b in range(B):
                infeasible[b, k] |= inf[b]
                saturated[b, k] |= sat[b]
                cb = divergence_code(x_new, b, u_app, pos_ref, b if Br > 1 else 0, bound)
                if cb > 0 and not frozen[b]:
                    code[b] = cb
                    diverged_at[b] = tk + (j + 1) * dt
                    frozen[b] = True
                    any_frozen = True
            if any_frozen:
                for b in range(B):
                    if frozen[b]:
                        copy_into(x_new[b], x[b])
            x = x_new
            if tau > 0:
                delay_i[0] += 1
                w = delay_i[0] % (tau + 1)
                for b in range(B):
                    for i in range(12):
                        delay_buf[b, w, i] = x[b, i]
        law_applied(cp, cs, u_cmd, u_alloc)
        if plant_sig:
            plant_signals(plant, u_alloc, fsig, bsig, plant_f, plant_b)
        for b in range(B):  # the logs, member by member
            for i in range(4):
                Ucmd[b, k, i] = u_cmd[b, i]
                U[b, k, i] = u_app[b, i]
            for i in range(12):
                X[b, k + 1, i] = x[b, i]
            for j in range(fcols.shape[0]):
                flog[b, k, j] = fsig[b, fcols[j]]
            for j in range(bcols.shape[0]):
                blog[b, k, j] = bsig[b, bcols[j]]
        done = True
        for b in range(B):
            done = done and frozen[b]
        if done and first < 0:
            first = k
            if may_stop:
                for b in range(B):
                    for i in range(k + 2, X.shape[1]):
                        copy_into(X[b, i], X[b, k + 1])
                return k + 1, x, True, k
    return k1, x, False, first


#: The loop for the laws and plants of this package, cached on disk; a law or plant defined
#: elsewhere runs in :data:`_run_fresh`, compiled once per process, so an edit of it is never
#: hidden by a stale cache (Numba's cache does not see a change in a function the cached one
#: calls).
_run_cached = njit(cache=True, nogil=True)(_run_py)
_run_fresh = njit(cache=False, nogil=True)(_run_py)


def _typeof_once(v, memo):
    """``typeof(v)``, a record or tuple typed once per object held in ``memo`` (id →
    (object, type)): a run's records are the same objects in every chunk, and typing their
    arrays is most of a chunk's call overhead."""
    if not isinstance(v, tuple):
        return typeof(v)
    hit = memo.get(id(v))
    if hit is None or hit[0] is not v:
        hit = memo[id(v)] = (v, typeof(v))
    return hit[1]


def run_chunk(form, gains, state, *args, memo=None):
    """:func:`_run_py` (the loop above) with the records ``gains``, ``state`` (``form``'s, or
    one slice of them) of the :class:`CompiledForm` ``form``; ``args`` as it lists them. The
    loop is cached on disk when both the law and the plant record are this package's.
    ``memo``: a dict kept over a run's chunks, so its records are typed once.

    The specialisation is chosen by the arguments' full Numba types, the records' classes
    included: Numba's call-time type cache tells tuples apart by their elements only, so two
    laws whose records hold the same kinds of arrays would otherwise share one compiled loop.
    """
    plant = args[5]  # a plant record defined elsewhere is not cached either
    ours = (type(plant).__module__ or "").split(".")[0] == "quadsmc"
    run = _run_cached if form.cache and ours else _run_fresh
    memo = {} if memo is None else memo
    sig = (_typeof_once(gains, memo), _typeof_once(state, memo),
           types.BaseTuple.from_types([_typeof_once(v, memo) for v in args], tuple))
    compiled = run.overloads.get(sig)
    if compiled is None:
        run.compile(sig)
        compiled = run.overloads[sig]
    return compiled.entry_point(gains, state, args)
