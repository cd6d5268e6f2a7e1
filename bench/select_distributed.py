"""Distributed exact greedy selection on a Dask LocalCluster against the single-machine one:
identical picks, time, and peak memory per worker.

Usage::

    python bench/select_distributed.py [--n 200000] [--m 1000] [--d 90] [--workers 2]

The frames are ``bench/bench_select.py``'s synthetic motion (the same generator, seed 0). The
single-machine selection (``gkpca.greedy_select``, blocked) runs in a fresh interpreter
(``bench_select.py``'s child; peak = its VmHWM). For the distributed one, each worker builds
its own rows (a Dask array whose blocks are generated on the workers, so no frame passes
through the client), one shard actor per worker keeps them; the peak is each worker process's
VmHWM after the selection. The picks are compared in full.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

GEN = r"""
import numpy as np
def motion(n, d):
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 2 * np.pi, size=(n, 1))
    phases = np.hstack([np.sin(k * t + rng.uniform(0, 6)) for k in range(1, 4)] +
                       [np.cos(k * t) for k in range(1, 4)])
    X = np.tanh(phases @ rng.normal(size=(6, d))) + 0.05 * rng.normal(size=(n, d))
    return np.ascontiguousarray(X)
"""

SINGLE = (
    GEN
    + r"""
import json, sys, time
import gkpca
def hwm():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    return 0
n, d, m = (int(v) for v in sys.argv[1:4])
X = motion(n, d)
sigma = gkpca.median_distance(X)
t0 = time.perf_counter()
s = gkpca.greedy_select(X, sigma=sigma, n_basis=m)
dt = time.perf_counter() - t0
print(json.dumps({"seconds": dt, "peak": hwm(), "sigma": sigma,
                  "indices": [int(v) for v in s.indices],
                  "mean": s.residual_mean.tolist()}))
"""
)


def _rows(lo: int, hi: int, n: int, d: int) -> np.ndarray:
    """Rows ``lo..hi`` of the generator's N frames without building all N: the same random
    stream, drawn in pieces (numpy's ``Generator`` gives the same numbers drawn in pieces as
    at once; ``main`` checks this on a small case)."""
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 2 * np.pi, size=(n, 1))
    shifts = [rng.uniform(0, 6) for _ in range(3)]
    W = rng.normal(size=(6, d))
    step = 8192
    noise = []
    for a in range(0, hi, step):
        b = min(a + step, hi)
        z = rng.normal(size=(b - a, d))
        if b > lo:
            noise.append(z[max(lo - a, 0) :])
    tt = t[lo:hi]
    phases = np.hstack(
        [np.sin(k * tt + shifts[k - 1]) for k in range(1, 4)]
        + [np.cos(k * tt) for k in range(1, 4)]
    )
    return np.ascontiguousarray(np.tanh(phases @ W) + 0.05 * np.concatenate(noise))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200_000)
    ap.add_argument("--m", type=int, default=1000)
    ap.add_argument("--d", type=int, default=90)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    n, m, d = args.n, args.m, args.d
    print(f"N {n}, M {m}, d {d}; load average at start {os.getloadavg()}")
    ns: dict = {}
    exec(GEN, ns)
    assert np.array_equal(ns["motion"](5000, 7)[1234:4321], _rows(1234, 4321, 5000, 7))
    p = subprocess.run(
        [sys.executable, "-c", SINGLE, str(n), str(d), str(m)],
        check=True,
        capture_output=True,
        text=True,
    )
    single = json.loads(p.stdout)
    print(f"single machine: {single['seconds']:.1f} s, peak {single['peak'] / 2**30:.3f} GiB")

    import dask.array as da
    from dask import delayed
    from distributed import Client, LocalCluster

    from gkpca import _core, distributed

    with (
        LocalCluster(
            n_workers=args.workers,
            processes=True,
            threads_per_worker=1,
            dashboard_address=None,
            memory_limit=0,
        ) as cluster,
        Client(cluster) as client,
    ):
        bounds = distributed._bounds(n, args.workers, _core.SHARD_CHUNK)
        parts = [
            da.from_delayed(delayed(_rows)(lo, hi, n, d), shape=(hi - lo, d), dtype=np.float64)
            for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)
        ]
        X = da.concatenate(parts)
        base = client.run(distributed._peak_rss_bytes)
        t0 = time.perf_counter()
        got = distributed.greedy_select_distributed(
            X, single["sigma"], n_basis=m, client=client, return_memory=True
        )
        dt = time.perf_counter() - t0
    same = [int(v) for v in got.indices] == single["indices"]
    same_curve = got.residual_mean.tolist() == single["mean"]
    peaks = [mem["peak_rss"] for mem in got.memory]
    print(f"load average at end {os.getloadavg()}")
    print(f"worker peak before selection: {[round(v / 2**30, 3) for v in base.values()]} GiB")
    print("| run | time s | peak GiB per process | peak / single | identical picks |")
    print("|---|---|---|---|---|")
    print(
        f"| single machine (blocked greedy) | {single['seconds']:.1f} | "
        f"{single['peak'] / 2**30:.3f} | 1 | - |"
    )
    worst = max(peaks)
    print(
        f"| {args.workers} Dask workers (shards) | {dt:.1f} | "
        f"{', '.join(f'{v / 2**30:.3f}' for v in peaks)} | {worst / single['peak']:.3f} | "
        f"{same} (curve {same_curve}) |"
    )
    shard = [mem["shard_bytes"] for mem in got.memory]
    print(f"shard bytes (rows, residuals, factor): {[round(v / 2**30, 3) for v in shard]} GiB")


if __name__ == "__main__":
    main()
