"""A run's random streams, many runs at once: the uniform doubles of
``numpy.random.default_rng(SeedSequence([seed, run, stream]))``, compiled.

:func:`quadsmc.studies.draws.run_generator` builds one NumPy ``Generator`` per run and stream
(about 8 µs: the ``SeedSequence``, then ``PCG64`` hashing it into its state). For draws that
are plain uniform doubles (``Generator.random`` and ``Generator.uniform``) :func:`doubles`
computes the same numbers for a whole batch of runs in one compiled call, to the bit: the
``SeedSequence`` hash of the entropy words (NumPy's ``mix_entropy`` and
``generate_state``), ``PCG64``'s seeding (``pcg64_set_seed``: ``state = 0``, ``inc = 2·seq
+ 1``, step, ``state += init``, step), its step ``state · M + inc`` (mod 2¹²⁸) and XSL-RR
output, and NumPy's ``next_double`` (``(next64 >> 11) · 2⁻⁵³``). Draws of other kinds
(``standard_normal``) still need the ``Generator``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["doubles"]

_M32 = np.uint64(0xFFFFFFFF)
_INIT_A, _MULT_A = np.uint64(0x43B0D7E5), np.uint64(0x931E8875)
_INIT_B, _MULT_B = np.uint64(0x8B51F9DD), np.uint64(0x58F38DED)
_MIX_L, _MIX_R = np.uint64(0xCA01F9DD), np.uint64(0x4973F715)
_SHIFT = np.uint64(16)
#: PCG64's 128-bit multiplier, high and low words.
_MUL_HI, _MUL_LO = np.uint64(2549297995355413924), np.uint64(4865540595714422341)
_POOL = 4


@njit(cache=True, nogil=True)
def _hashmix(value, h):
    """NumPy's ``hashmix`` on 32-bit words held in uint64; ``h`` the running constant
    (returned updated)."""
    value = (value ^ h) & _M32
    h = (h * _MULT_A) & _M32
    value = (value * h) & _M32
    value ^= value >> _SHIFT
    return value, h


@njit(cache=True, nogil=True)
def _mix(x, y):
    r = ((_MIX_L * x) - (_MIX_R * y)) & _M32
    r ^= r >> _SHIFT
    return r


@njit(cache=True, nogil=True)
def _mul_hi(a, b):
    """The high 64 bits of the 128-bit product of two uint64."""
    a_lo, a_hi = a & _M32, a >> np.uint64(32)
    b_lo, b_hi = b & _M32, b >> np.uint64(32)
    ll = a_lo * b_lo
    lh = a_lo * b_hi
    hl = a_hi * b_lo
    hh = a_hi * b_hi
    mid = (ll >> np.uint64(32)) + (lh & _M32) + (hl & _M32)
    return hh + (lh >> np.uint64(32)) + (hl >> np.uint64(32)) + (mid >> np.uint64(32))


@njit(cache=True, nogil=True)
def _step(s_hi, s_lo, i_hi, i_lo):
    """``state · M + inc`` mod 2¹²⁸."""
    hi = _mul_hi(s_lo, _MUL_LO) + s_hi * _MUL_LO + s_lo * _MUL_HI
    lo = s_lo * _MUL_LO
    lo2 = lo + i_lo
    carry = np.uint64(1) if lo2 < lo else np.uint64(0)
    return hi + i_hi + carry, lo2


@njit(cache=True, nogil=True)
def _seeded(ent, n_ent):
    """PCG64's ``(state_hi, state_lo, inc_hi, inc_lo)`` seeded by the ``SeedSequence`` of the
    32-bit entropy words ``ent[:n_ent]`` (NumPy's ``mix_entropy``, ``generate_state(4,
    uint64)``, ``pcg64_set_seed``)."""
    pool = np.empty(_POOL, np.uint64)
    h = _INIT_A
    for i in range(_POOL):
        pool[i], h = _hashmix(ent[i] if i < n_ent else np.uint64(0), h)
    for i_src in range(_POOL):
        for i_dst in range(_POOL):
            if i_src != i_dst:
                v, h = _hashmix(pool[i_src], h)
                pool[i_dst] = _mix(pool[i_dst], v)
    for i_src in range(_POOL, n_ent):
        for i_dst in range(_POOL):
            v, h = _hashmix(ent[i_src], h)
            pool[i_dst] = _mix(pool[i_dst], v)
    words = np.empty(8, np.uint64)  # 8 words, read as little-endian pairs
    hb = _INIT_B
    for i in range(8):
        v = pool[i % _POOL] ^ hb
        hb = (hb * _MULT_B) & _M32
        v = (v * hb) & _M32
        v ^= v >> _SHIFT
        words[i] = v
    seed_hi = words[0] | (words[1] << np.uint64(32))
    seed_lo = words[2] | (words[3] << np.uint64(32))
    seq_hi = words[4] | (words[5] << np.uint64(32))
    seq_lo = words[6] | (words[7] << np.uint64(32))
    # pcg_setseq_128_srandom_r: inc = seq << 1 | 1; state = 0; step; state += seed; step
    i_hi = (seq_hi << np.uint64(1)) | (seq_lo >> np.uint64(63))
    i_lo = (seq_lo << np.uint64(1)) | np.uint64(1)
    s_hi, s_lo = _step(np.uint64(0), np.uint64(0), i_hi, i_lo)
    lo = s_lo + seed_lo
    carry = np.uint64(1) if lo < s_lo else np.uint64(0)
    s_hi, s_lo = _step(s_hi + seed_hi + carry, lo, i_hi, i_lo)
    return s_hi, s_lo, i_hi, i_lo


@njit(cache=True, nogil=True)
def _doubles(ent, n_ent, out):
    scale = 1.0 / 9007199254740992.0
    for r in range(ent.shape[0]):
        s_hi, s_lo, i_hi, i_lo = _seeded(ent[r], n_ent[r])
        for j in range(out.shape[1]):
            s_hi, s_lo = _step(s_hi, s_lo, i_hi, i_lo)
            rot = s_hi >> np.uint64(58)
            v = s_hi ^ s_lo
            v = (v >> rot) | (v << ((np.uint64(64) - rot) & np.uint64(63)))
            out[r, j] = np.float64(v >> np.uint64(11)) * scale


def _words(n: int) -> list[int]:
    """A non-negative integer's 32-bit words, least significant first (``[0]`` for 0), as
    ``SeedSequence`` reads an entropy integer."""
    w = [n & 0xFFFFFFFF]
    n >>= 32
    while n:
        w.append(n & 0xFFFFFFFF)
        n >>= 32
    return w


def doubles(seed: int, runs, stream: int, n: int) -> np.ndarray:
    """The first ``n`` uniform doubles of stream ``SeedSequence([seed, run, stream])`` of
    every run in ``runs``.

    Parameters
    ----------
    seed : int
        Campaign seed, >= 0.
    runs : array_like of int, shape (R,)
        Run indices, each >= 0.
    stream : int
        The stream's index (:data:`quadsmc.studies.draws.STREAMS`), >= 0.
    n : int
        Doubles per run.

    Returns
    -------
    ndarray, shape (R, n)
        Row ``i`` equals ``default_rng(SeedSequence([seed, runs[i], stream])).random(n)``
        bit for bit.

    Raises
    ------
    ValueError
        A negative seed, run or stream.

    Examples
    --------
    >>> import numpy as np
    >>> u = doubles(3, [0, 7], 1, 4)
    >>> bool(np.array_equal(u[1], np.random.default_rng(np.random.SeedSequence([3, 7, 1])).random(4)))
    True
    """
    runs = np.ascontiguousarray(runs, dtype=np.int64).reshape(-1)
    seed, stream = int(seed), int(stream)
    if seed < 0 or stream < 0 or (runs.size and int(runs.min()) < 0):
        raise ValueError(f"seed = {seed!r}, stream = {stream!r}, runs: expected integers >= 0 "
                         "(SeedSequence entropy)")
    head, tail = _words(seed), _words(stream)
    u = runs.astype(np.uint64)
    hi = u >> np.uint64(32)
    two = hi > 0  # runs of two words
    h = len(head)
    ent = np.zeros((runs.size, h + 2 + len(tail)), np.uint64)
    ent[:, :h] = head
    ent[:, h] = u & np.uint64(0xFFFFFFFF)
    ent[~two, h + 1:h + 1 + len(tail)] = tail
    ent[two, h + 1] = hi[two]
    ent[two, h + 2:] = tail
    n_ent = np.where(two, h + 2 + len(tail), h + 1 + len(tail)).astype(np.int64)
    out = np.empty((runs.size, int(n)))
    _doubles(ent, n_ent, out)
    return out
