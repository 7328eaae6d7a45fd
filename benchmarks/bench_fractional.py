"""Benchmark and accuracy table of quadsmc.controllers.fractional (SPEC §6).

Run ``python benchmarks/bench_fractional.py`` (about 30 s) for both parts, or pass
``--perf`` or ``--accuracy`` for one. Output lines are ``name: value unit``.

Performance: cost per step (µs) and state size (bytes) of each memory mode at history lengths
10³, 10⁴, 10⁵ with sample shape (1000, 4). Where running there would take too long (``full``
beyond 10³ steps at (1000, 4): O(k) per step, 3.2 GB of history at 10⁵; ``window`` at 10⁵), the
figure is extrapolated and the line says so, together with the measurement it is scaled
from; ``full`` is also measured at all three lengths with shape (4,).

Accuracy: relative error against the closed forms of SPEC §6 at t = 20 s, dt = 1 ms, each
mode at its defaults; ``docs/fractional.md`` quotes this table.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from scipy.special import gamma

from quadsmc.controllers.fractional import DEFAULT_WINDOW, FractionalOperator

SHAPE = (1000, 4)
HISTORY = (1_000, 10_000, 100_000)
BLOCK = 200  # steps timed at each history length
ORDER = -0.8  # the NN-FISMC integral, 1 − σ with σ = 0.2


def _time_to(op, x, checkpoints):
    """Step op up to each checkpoint; time the BLOCK steps that end there. Returns {k: µs}."""
    out = {}
    for k in checkpoints:
        while op.k < k - BLOCK:
            op.step(x)
        start = time.perf_counter()
        while op.k < k:
            op.step(x)
        out[k] = (time.perf_counter() - start) / BLOCK * 1e6
    return out


def performance():
    """Print cost per step and state bytes for each mode (SPEC §6 cost claims)."""
    rng = np.random.default_rng(0)
    x = rng.standard_normal(SHAPE)
    channels = math.prod(SHAPE)
    print(f"# performance: order {ORDER}, dt 1e-3, shape {SHAPE}, {BLOCK} steps timed per point")

    op = FractionalOperator(ORDER, 1e-3, SHAPE, memory="oustaloup")
    for k, us in _time_to(op, x, HISTORY).items():
        print(f"oustaloup k={k} shape={SHAPE}: {us:.1f} us/step")
        print(f"oustaloup k={k} throughput: {channels / us:.3g} 1e6 channel-samples/s")
        print(f"oustaloup k={k} state: {op.nbytes} bytes")

    L = DEFAULT_WINDOW
    op = FractionalOperator(ORDER, 1e-3, SHAPE, memory="window")
    times = _time_to(op, x, HISTORY[:2])
    for k in HISTORY[:2]:
        print(f"window L={L} k={k} shape={SHAPE}: {times[k]:.1f} us/step (measured)")
    print(
        f"window L={L} k={HISTORY[2]} shape={SHAPE}: {times[HISTORY[1]]:.1f} us/step "
        f"(extrapolated from k={HISTORY[1]}: for k >= L the ring buffer is full, same work)"
    )
    for k in HISTORY:
        print(f"window L={L} k={k} state: {op.nbytes} bytes")

    one = (4,)
    op = FractionalOperator(ORDER, 1e-3, SHAPE)
    full_big = _time_to(op, x, (HISTORY[0],))[HISTORY[0]]
    print(f"full k={HISTORY[0]} shape={SHAPE}: {full_big:.1f} us/step (measured)")
    print(f"full k={HISTORY[0]} state: {op.nbytes} bytes (measured; buffer doubles when full)")
    op_one = FractionalOperator(ORDER, 1e-3, one)
    times_one = _time_to(op_one, x[0], HISTORY)
    for k in HISTORY:
        print(f"full k={k} shape={one}: {times_one[k]:.1f} us/step (measured)")
    for k in HISTORY[1:]:
        print(
            f"full k={k} shape={SHAPE}: {full_big * k / HISTORY[0]:.3g} us/step "
            f"(extrapolated linearly in k from k={HISTORY[0]})"
        )
        print(f"full k={k} state: {k * channels * 8} bytes (history alone, k*size*8)")


def _fit_sinusoid(t, y, omega):
    basis = np.stack([np.sin(omega * t), np.cos(omega * t), np.ones_like(t), t], axis=1)
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return complex(coef[0], coef[1])


def accuracy():
    """Print relative errors against the closed forms of SPEC §6 for each mode at defaults."""
    dt, n, omega = 1e-3, 20_001, 2 * math.pi
    t = np.arange(n) * dt
    signals = np.stack([np.ones(n), t, t**2, np.sin(omega * t)], axis=1)
    names = ("1", "t", "t^2")
    print(f"# accuracy: dt {dt}, t_end {t[-1]:.0f} s, defaults of each mode "
          f"(window L={DEFAULT_WINDOW}); relative error at t_end")
    for order in (0.2, -0.8, 0.5, 1.5):
        exact = [gamma(p + 1) / gamma(p + 1 - order) * t[-1] ** (p - order) for p in (0, 1, 2)]
        sine = omega**order * np.exp(1j * order * math.pi / 2)
        for memory in ("full", "window", "oustaloup"):
            op = FractionalOperator(order, dt, (4,), memory=memory)
            y = np.array([op.step(s) for s in signals])
            for name, value, ref in zip(names, y[-1, :3], exact):
                print(f"accuracy order={order} f={name} memory={memory}: "
                      f"{abs(value / ref - 1):.2e} relative")
            tail = t >= t[-1] - 2.0
            got = _fit_sinusoid(t[tail], y[tail, 3], omega)
            print(f"accuracy order={order} f=sin(2pi t) steady state memory={memory}: "
                  f"{abs(got / sine - 1):.2e} relative")


def main(argv=None):
    """Run the benchmark; ``--perf`` or ``--accuracy`` selects one part."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--perf", action="store_true", help="performance figures only")
    parser.add_argument("--accuracy", action="store_true", help="accuracy table only")
    args = parser.parse_args(argv)
    both = not (args.perf or args.accuracy)
    if args.perf or both:
        performance()
    if args.accuracy or both:
        accuracy()


if __name__ == "__main__":
    main()
