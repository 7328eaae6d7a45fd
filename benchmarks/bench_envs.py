"""Environment steps per second of the vector environment at B = 1, 64, 1024.

Ours: ``quadsmc/step-v0`` (the benchmark's step task, 2 RK4 plant steps of 1 ms per env
step, rotor limits and lag), through ``gymnasium.make_vec(…,
vectorization_mode="vector_entry_point")``, random actions drawn beforehand (so the figure
is the environment's, not the sampler's), autoreset on; ``rotors`` mode (no controller in
the loop) and ``residual`` over ``pid`` (the controller's compiled step member by member).
Each figure is B × steps / wall time of the fastest of three repeats, warm (kernels
compiled). The peer, where it is importable: crazyflow's Gymnasium environment
(``DroneReachPos-v0`` through ``gymnasium.make_vec``, JAX on this CPU), likewise with random
actions. A peer that is not importable is named in a ``#`` line and left out.
"""

from __future__ import annotations

import argparse
import os
import time

# crazyflow refuses a SciPy imported without the array API on (as in bench_peers.py).
os.environ.setdefault("SCIPY_ARRAY_API", "1")

import numpy as np  # noqa: E402

from targets import target_line  # noqa: E402

SIZES = (1, 64, 1024)
#: Env-steps each measurement aims at (at least 200 steps per member, at most 5000).
WORK = 1_000_000
#: Env-steps per second at B = 1024 (rotors mode).
TARGET = 1e6


def _steps(batch: int) -> int:
    return int(min(5000, max(200, WORK // batch)))


def _rate(env, batch, n, seed=0):
    rng = np.random.default_rng(seed)
    space = env.single_action_space
    actions = rng.uniform(space.low, space.high, (n, batch, *space.shape)).astype(space.dtype)
    env.reset(seed=seed)
    for a in actions[:5]:  # compiled, warm
        env.step(a)
    best = np.inf
    for _ in range(3):
        env.reset(seed=seed)
        t0 = time.perf_counter()
        for a in actions:
            env.step(a)
        best = min(best, time.perf_counter() - t0)
    return batch * n / best


def ours(mode: str, batch: int) -> float:
    import gymnasium as gym
    import quadsmc.envs  # noqa: F401  (registers the ids)

    env = gym.make_vec("quadsmc/step-v0", num_envs=batch, vectorization_mode="vector_entry_point",
                       mode=mode)
    return _rate(env, batch, _steps(batch))


def crazyflow(batch: int) -> float | None:
    import importlib

    import gymnasium as gym

    for module in ("crazyflow.envs", "crazyflow.gymnasium_envs"):  # newer, older releases
        try:
            importlib.import_module(module)  # registers its ids
            break
        except ImportError:
            continue
    else:
        return None
    env = gym.make_vec("DroneReachPos-v0", num_envs=batch, device="cpu")
    return _rate(env, batch, _steps(batch))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    args = ap.parse_args(argv)
    for B in args.sizes:
        for mode in ("rotors", "residual"):
            r = ours(mode, B)
            print(f"envs.{mode}.B{B}: {r:.3g} env-steps/s")
            if mode == "rotors" and B == 1024:
                print(target_line("envs.rotors.B1024", r, "env-steps/s", TARGET, at_least=True))
        try:
            cf = crazyflow(B)
        except Exception as exc:  # a peer's failure is reported, not ours
            print(f"# crazyflow at B = {B}: {type(exc).__name__}: {exc}")
            continue
        if cf is None:
            print("# crazyflow: not importable (docs/speed.md, 'Peers')")
        else:
            print(f"envs.crazyflow.B{B}: {cf:.3g} env-steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
