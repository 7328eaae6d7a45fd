"""Soak: a long campaign with its memory sampled; flat after warm-up, no growth per chunk.

``run_campaign`` of ``--runs`` runs of ``--duration`` simulated seconds (default 10 000 x 100 s =
10^6 vehicle-seconds, pid at 200 Hz, chunks of 20) on the embedded cluster a campaign starts
(``--workers`` single-threaded processes, quadsmc's worker settings). Every ``--every`` seconds a
sampler reads the resident memory (RSS) of each worker process (this process's children that
multiprocessing spawned) and of the campaign's own process (client and scheduler), with the number
of chunks finished. After the warm-up (the first 10 % of the chunks) the samples are cut into 10
windows of equal chunk counts; in each, a process's floor (least RSS: between chunks) and peak
(most: inside one) are taken. Printed per process: floor and peak of the first and last window, and
the growth of the floor and of the peak per 100 chunks from least-squares lines through the windows
(the floor moves with what the allocator hands back; the peak, reached in every chunk, is the
steadier of the two). A leak of a chunk's worth of arrays (tens of MB per chunk here) would show as
hundreds of MB per 100 chunks; allocator noise is a few MB either way.
The final aggregation (concatenating every run's metrics) is a peak of its own, after the
chunks, reported apart.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time

import numpy as np


def _rss(proc=None) -> float:
    """Resident memory of ``proc`` (default this process), MB."""
    import psutil

    return (proc or psutil.Process()).memory_info().rss / 2**20


def _workers() -> list:
    """The worker processes of the embedded cluster: spawned children, not the resource
    tracker, in pid order."""
    import psutil

    out = []
    for child in psutil.Process().children(recursive=True):
        try:
            cmd = " ".join(child.cmdline())
        except psutil.Error:
            continue
        if "spawn_main" in cmd and "resource_tracker" not in cmd:
            out.append(child)
    return sorted(out, key=lambda p: p.pid)


def _windows(samples, key, first, last, n=10):
    """(floor, peak) of ``key`` over ``n`` windows of finished-chunk counts in [first, last]."""
    edges = np.linspace(first, last, n + 1)
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        vals = [s[key] for s in samples if lo <= s["chunks"] <= hi and key in s]
        if vals:
            out.append((0.5 * (lo + hi), min(vals), max(vals)))
    return out


def main(argv=None):
    import psutil

    from quadsmc import scenario_from_dict
    from quadsmc.studies.campaign import run_campaign

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10000)
    ap.add_argument("--duration", type=float, default=100.0, help="simulated s per run")
    ap.add_argument("--dt", type=float, default=0.005)
    ap.add_argument("--chunk", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--every", type=float, default=0.5, help="s between samples")
    args = ap.parse_args(argv)
    sc = scenario_from_dict({
        "name": "soak", "simulation": {"duration": args.duration, "dt": args.dt},
        "initial": {"state": [0, 0, 1] + [0] * 9},
        "reference": {"x": "sin(0.5*t)", "y": "cos(0.3*t)", "z": "1 + 0.2*sin(t)"},
        "disturbance": {"z": "0.5*sin(2*t)"}, "controller": {"name": "pid"},
        "montecarlo": {"uncertainty": {"delta": 0.2}}})
    n_chunks = -(-args.runs // args.chunk)
    print(f"{args.runs} runs x {args.duration:g} s at {1 / args.dt:g} Hz = "
          f"{args.runs * args.duration:.3g} vehicle-s in {n_chunks} chunks of {args.chunk}; "
          f"{args.workers} workers on {os.cpu_count()} cores; load average "
          f"{os.getloadavg()[0]:.1f}", flush=True)
    samples, state = [], {"stop": False}
    with tempfile.TemporaryDirectory(prefix="quadsmc-soak-") as out:
        ledger = os.path.join(out, "chunks", "ledger.jsonl")

        def sample():
            while not state["stop"]:
                workers = {}
                for i, proc in enumerate(_workers()):
                    try:
                        workers[f"worker{i}"] = _rss(proc)
                    except psutil.Error:  # a sample lost, not the soak
                        pass
                try:
                    with open(ledger) as f:
                        chunks = sum(1 for _ in f)
                except FileNotFoundError:
                    chunks = 0
                samples.append({"t": time.perf_counter(), "chunks": chunks, "client": _rss(),
                                **workers})
                time.sleep(args.every)

        sampler = threading.Thread(target=sample, daemon=True)
        t0 = time.perf_counter()
        sampler.start()
        res = run_campaign(sc, ["pid"], runs=args.runs, chunk=args.chunk, out=out,
                           workers=args.workers)
        wall = time.perf_counter() - t0
        state["stop"] = True
        sampler.join()
    full = [s["t"] for s in samples if s["chunks"] >= n_chunks]
    t_chunks = full[0] if full else samples[-1]["t"]
    warm = max(1, n_chunks // 10)
    print(f"soak.wall: {wall:.1f} s")
    print(f"soak.vehicle_seconds: {args.runs * args.duration:.3g} vehicle-s")
    print(f"soak.throughput: {args.runs * args.duration / wall:.0f} vehicle-s/s")
    print(f"soak.failures: {res.failures} runs")
    print(f"soak.samples: {len(samples)}")
    keys = sorted({k for s in samples for k in s if k.startswith(("worker", "client"))})
    during = [s for s in samples if s["t"] <= t_chunks]
    after = [s for s in samples if s["t"] > t_chunks]
    for key in keys:
        w = _windows(during, key, warm, n_chunks)
        if len(w) < 2:
            continue
        x, floor, peak = (np.array(v) for v in zip(*w))
        slope, peak_slope = (np.polyfit(x, v, 1)[0] * 100 for v in (floor, peak))
        print(f"soak.{key}.floor_first_window: {floor[0]:.0f} MB")
        print(f"soak.{key}.floor_last_window: {floor[-1]:.0f} MB")
        print(f"soak.{key}.peak_first_window: {peak[0]:.0f} MB")
        print(f"soak.{key}.peak_last_window: {peak[-1]:.0f} MB")
        print(f"soak.{key}.floor_growth: {slope:.1f} MB per 100 chunks")
        print(f"soak.{key}.peak_growth: {peak_slope:.1f} MB per 100 chunks")
    if after:
        print(f"soak.client.aggregation_peak: {max(s['client'] for s in after):.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
