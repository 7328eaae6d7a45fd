"""Run every benchmark and print its figures: ``python benchmarks/run.py [NAME ...]``.

Each ``benchmarks/bench_NAME.py`` exposes ``main(argv=None)`` and prints ``name: value unit``
lines. Without arguments all of them run (a few minutes); name some to run only those, e.g.
``python benchmarks/run.py plant controllers``. Figures are wall-clock measurements on the
machine at hand: rerun them rather than trusting a number from elsewhere.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def available() -> dict[str, Path]:
    return {p.stem.removeprefix("bench_"): p for p in sorted(HERE.glob("bench_*.py"))}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    benches = available()
    names = argv or list(benches)
    unknown = [n for n in names if n not in benches]
    if unknown:
        print(f"error: benchmark {unknown[0]!r}: expected one of {', '.join(benches)}",
              file=sys.stderr)
        return 2
    for name in names:
        spec = importlib.util.spec_from_file_location(f"bench_{name}", benches[name])
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        print(f"== {name}", flush=True)
        t0 = time.perf_counter()
        mod.main([])
        print(f"{name}.wall: {time.perf_counter() - t0:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
