"""Run every benchmark and print its figures: ``python benchmarks/run.py [NAME ...]``.

Each ``benchmarks/bench_NAME.py`` exposes ``main(argv=None)`` and prints ``name: value unit``
lines. Without arguments all of them run (a few minutes); name some to run only those, e.g.
``python benchmarks/run.py plant controllers``. ``--out DIR`` also writes the figures as a
table, ``DIR/figures.csv`` and ``DIR/figures.parquet`` (columns benchmark, name, value, unit).
Figures are wall-clock measurements on the machine at hand: rerun them rather than trusting a
number from elsewhere.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import re
import sys
import time
from pathlib import Path

# Before any benchmark imports SciPy: the peers (crazyflow) need its array API on.
os.environ.setdefault("SCIPY_ARRAY_API", "1")

HERE = Path(__file__).resolve().parent


def available() -> dict[str, Path]:
    return {p.stem.removeprefix("bench_"): p for p in sorted(HERE.glob("bench_*.py"))}


_FIGURE = re.compile(r"^(?P<name>[^#:][^:]*):\s+(?P<value>[-+]?(?:[0-9.]+(?:e[-+]?[0-9]+)?|nan|inf))"
                     r"(?:\s+(?P<unit>.*))?$", re.IGNORECASE)


class _Tee(io.TextIOBase):
    """Echo to the terminal and keep the lines, to read the figures back."""

    def __init__(self, out):
        self.out, self.lines = out, []

    def write(self, s):
        self.out.write(s)
        self.lines.append(s)
        return len(s)

    def flush(self):
        self.out.flush()


def figures_table(bench: str, text: str) -> list[dict]:
    """The ``name: value unit`` lines of one benchmark's output as rows."""
    rows = []
    for line in text.splitlines():
        m = _FIGURE.match(line.strip())
        if m:
            rows.append({"benchmark": bench, "name": m["name"], "value": float(m["value"]),
                         "unit": (m["unit"] or "").strip()})
    return rows


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    out = None
    if "--out" in argv:
        i = argv.index("--out")
        if i + 1 >= len(argv):
            print("error: --out: expected a folder", file=sys.stderr)
            return 2
        out = Path(argv[i + 1])
        del argv[i:i + 2]
    benches = available()
    names = argv or list(benches)
    unknown = [n for n in names if n not in benches]
    if unknown:
        print(f"error: benchmark {unknown[0]!r}: expected one of {', '.join(benches)}",
              file=sys.stderr)
        return 2
    rows = []
    for name in names:
        spec = importlib.util.spec_from_file_location(f"bench_{name}", benches[name])
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        print(f"== {name}", flush=True)
        t0 = time.perf_counter()
        tee = _Tee(sys.stdout)
        with contextlib.redirect_stdout(tee):
            mod.main([])
            print(f"{name}.wall: {time.perf_counter() - t0:.1f} s", flush=True)
        rows += figures_table(name, "".join(tee.lines))
    if out is not None:
        import pandas as pd

        from quadsmc.table_files import write_table

        for path in write_table(out / "figures.csv", pd.DataFrame(
                rows, columns=["benchmark", "name", "value", "unit"])):
            print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
