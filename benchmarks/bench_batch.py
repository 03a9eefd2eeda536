"""Batch throughput: scans per minute on a local Dask cluster of 1 and 2 workers, beside ideal scaling.

Run (from the repository root)::

    .venv/bin/python -m benchmarks.bench_batch                 # 16 scans, rig scale 0.25
    .venv/bin/python -m benchmarks.bench_batch --scans 40 --rig-scale 0.125 --workers 1 2

Each run is a fresh store in a temporary folder with the same virtual items (plane scene,
Gray code, seeds 0 .. N-1) and the full pipeline (decode, reconstruct, clean, measure
flatness). The time is the whole of ``run_batch`` after the cluster is up: a warm-up batch
of one scan per worker is run first on the same cluster, so the worker processes have
imported lightscan and compiled its kernels before the clock starts. Ideal scaling is the
1-worker rate times the worker count; the efficiency is measured / ideal. The cluster is
the one ``run_batch`` starts (``lightscan.batch.run.local_cluster``: each worker's compiled
kernels get CPUs // workers threads, so one worker alone uses every core for its kernels
and the rest of a scan -- rendering, file writing -- is what more workers add). The
machine's CPU count bounds what more workers can give, and other load on it lowers both
rates: read the figures beside the load average printed with them.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["main", "measure_throughput"]


def measure_throughput(n_workers: int, n_scans: int, rig_scale: float) -> float:
    """Scans per minute of one batch of ``n_scans`` virtual scans on ``n_workers`` local workers."""
    from distributed import Client

    from lightscan.batch import BatchSpec, MeasureStep, Pipeline, VirtualItems
    from lightscan.batch.run import local_cluster, process_item

    pipeline = Pipeline(("decode", "reconstruct", "clean", "measure"), measure=MeasureStep("flatness"))
    with tempfile.TemporaryDirectory() as tmp:
        warm = BatchSpec(store=str(Path(tmp) / "warm"), pipeline=pipeline,
                         virtual=(VirtualItems(rig_scale=rig_scale, seed=10_000, count=n_workers),))  # fmt: skip
        spec = BatchSpec(store=str(Path(tmp) / "store"), pipeline=pipeline,
                         virtual=(VirtualItems(rig_scale=rig_scale, seed=0, count=n_scans),))  # fmt: skip
        with local_cluster(n_workers) as cluster, Client(cluster) as client:
            for s in (warm, spec):
                from lightscan.batch.store import ScanStore

                ScanStore(s.store).close()
            # warm-up: one scan on each worker (imports, numba compilation)
            workers = list(client.scheduler_info()["workers"])
            futs = [
                client.submit(
                    process_item,
                    item.to_dict(),
                    pipeline.to_dict(),
                    warm.item_key(item),
                    warm.store,
                    workers=[w],
                    pure=False,
                )
                for item, w in zip(warm.items(), workers, strict=True)
            ]
            client.gather(futs)
            t0 = time.perf_counter()
            futs = [
                client.submit(
                    process_item, item.to_dict(), pipeline.to_dict(), spec.item_key(item), spec.store, pure=False
                )
                for item in spec.items()
            ]
            results = client.gather(futs)
            elapsed = time.perf_counter() - t0
    done = sum(1 for r in results if r.status == "done")
    if done != n_scans:
        raise RuntimeError(f"only {done} of {n_scans} scans were made")
    return 60.0 * n_scans / elapsed


def main(argv: list[str] | None = None) -> int:
    """Print scans per minute for each worker count beside ideal scaling."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=16, help="scans per batch")
    parser.add_argument("--rig-scale", type=float, default=0.25, help="resolution scale of the virtual rig")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts to measure")
    args = parser.parse_args(argv)
    print(f"batch throughput: {args.scans} virtual scans (plane, gray, rig scale {args.rig_scale}), "
          f"decode + reconstruct + clean + measure; {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.1f} at the start")  # fmt: skip
    rates = {n: measure_throughput(n, args.scans, args.rig_scale) for n in args.workers}
    base = rates[min(rates)] / min(rates)
    print(f"{'workers':>8} {'scans/min':>10} {'ideal':>10} {'efficiency':>11}")
    for n, rate in rates.items():
        ideal = base * n
        print(f"{n:>8} {rate:>10.1f} {ideal:>10.1f} {100 * rate / ideal:>10.0f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
