"""Monte Carlo campaign throughput: runs of the paper cascade per second on Dask.

Runs the built-in ``montecarlo`` scenario (paper-shaped, 20 s at 1 kHz, with its [montecarlo]
draws) for ``--runs`` runs on a LocalCluster of one single-threaded process per core, once per
chunk size in ``--chunk``. Each chunk size gets a fresh cluster, started before the clock
(startup is printed separately), so the figures are the campaign itself: submitting, simulating,
computing metrics, writing chunk files, aggregating and plotting. Peak RSS is the largest
worker's. Worker CPU time is printed too: on a machine shared with other jobs the wall time
stretches, and CPU time / workers estimates the wall time the campaign would take with the
cores to itself. The paper cascade is used when registered, else ``pid`` (printed).
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time


def _usage() -> tuple[float, float]:
    """CPU seconds and peak RSS (MB) of the calling process."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime, r.ru_maxrss / 1024.0


def main(argv=None):
    from dask.distributed import Client, LocalCluster

    from quadsmc import load_scenario, registered
    from quadsmc.studies.campaign import DEFAULT_CHUNK, run_campaign

    cascade = "nn-bftsmc+nn-fismc"
    default = cascade if "nn-bftsmc" in {r[0] for r in registered()} else "pid"
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated s per run")
    ap.add_argument("--controller", default=default)
    ap.add_argument("--chunk", default=str(DEFAULT_CHUNK),
                    help="runs per task; a comma-separated list measures each")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args(argv)

    sc = load_scenario("montecarlo")
    sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(
        update={"duration": args.duration})})
    steps = sc.simulation.n_steps
    note = "" if args.controller == cascade else f" (not the paper cascade{'' if default == cascade else ': not registered'})"
    print(f"controller: {args.controller}{note}; {args.runs} runs x {args.duration:g} s at "
          f"{1 / sc.simulation.dt:g} Hz; {args.workers} workers on {os.cpu_count()} cores; "
          f"load average {os.getloadavg()[0]:.1f}", flush=True)
    for chunk in (int(c) for c in args.chunk.split(",")):
        t0 = time.perf_counter()
        with LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            startup = time.perf_counter() - t0
            cpu0 = sum(c for c, _ in client.run(_usage).values())
            with tempfile.TemporaryDirectory() as out:
                t1 = time.perf_counter()
                res = run_campaign(sc, [args.controller], runs=args.runs, chunk=chunk,
                                   out=out, scheduler=cluster.scheduler_address)
                wall = time.perf_counter() - t1
            usage = client.run(_usage).values()
            cpu = sum(c for c, _ in usage) - cpu0
            rss = max(m for _, m in usage)
        tag = f"campaign.C{chunk}"
        print(f"{tag}.cluster_startup: {startup:.1f} s")
        print(f"{tag}.wall: {wall:.1f} s")
        print(f"{tag}.runs_per_s: {args.runs / wall:.3g} runs/s")
        print(f"{tag}.vehicle_steps_per_s: {args.runs * steps / wall:.3g} vehicle-steps/s")
        print(f"{tag}.worker_cpu: {cpu:.1f} s")
        print(f"{tag}.wall_if_cores_free: {cpu / args.workers:.1f} s (worker CPU / workers)")
        print(f"{tag}.peak_worker_rss: {rss:.0f} MB")
        print(f"{tag}.diverged: {res.failures} runs", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
