"""Greedy reduced-set selection at scale: time and peak memory, one subprocess per size.

Usage::

    python bench/bench_select.py                      # N = 5k, 20k, 50k, 200k; d = 90; M = 1000
    python bench/bench_select.py --sizes 20000 --m 500 --selection rpcholesky

Each size runs in a fresh interpreter so that its peak resident set size (VmHWM) is its own.
The frames are synthetic motion-like data (smooth periodic trajectories of a few latent phases
mapped to d values, plus noise), the Gaussian width is the median pairwise distance, and the
selection stops at exactly M frames. Printed per size: the selection time, the peak RSS, the RSS
before selection (data and interpreter), the N x M factor's own size (8 N M bytes), and the
final mean / max residual. ``bench/run.py`` (``make bench``) uses the same child.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys

CHILD = r"""
import json, sys, time
import numpy as np
import gkpca
from gkpca import _core


def hwm():
    # Peak resident set of this process (VmHWM; ru_maxrss would include the parent's peak,
    # which Linux carries over fork and exec).
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) * 1024
    return 0


n, d, m = (int(v) for v in sys.argv[1:4])
selection, threads, variant = sys.argv[4:7]
rng = np.random.default_rng(0)
t = rng.uniform(0, 2 * np.pi, size=(n, 1))
phases = np.hstack([np.sin(k * t + rng.uniform(0, 6)) for k in range(1, 4)] +
                   [np.cos(k * t) for k in range(1, 4)])
X = np.tanh(phases @ rng.normal(size=(6, d))) + 0.05 * rng.normal(size=(n, d))
X = np.ascontiguousarray(X)
sigma = gkpca.median_distance(X)
n_jobs = None if threads == "all" else int(threads)
rss0 = hwm()
t0 = time.perf_counter()
if variant == "blocked":
    s = gkpca.greedy_select(
        X, sigma=sigma, n_basis=m, selection=selection, random_state=0, n_jobs=n_jobs
    )
    idx, mean, mx, stop = s.indices, s.residual_mean[-1], s.residual_max[-1], s.stop
else:  # plain greedy, step by step (the reference order)
    r = _core.greedy_select(X, sigma=sigma, n_basis=m, blocked=False)
    idx, mean, mx, stop = r["indices"], r["residual_mean"][-1], r["residual_max"][-1], r["stop"]
dt = time.perf_counter() - t0
peak = hwm()
print(json.dumps({"n": n, "d": d, "m": int(len(idx)), "seconds": dt, "peak": peak,
                  "before": rss0, "mean": float(mean), "max": float(mx), "stop": str(stop),
                  "head": [int(v) for v in idx[:50]]}))
"""


def run(
    n: int, d: int, m: int, selection: str = "greedy", threads: str = "all", blocked: bool = True
) -> dict:
    """One selection in a fresh interpreter: time, peak and starting resident set (VmHWM),
    final residuals, stop reason and the first 50 picks."""
    out = subprocess.run(
        [sys.executable, "-c", CHILD, str(n), str(d), str(m), selection, threads]
        + ["blocked" if blocked else "step"],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[5_000, 20_000, 50_000, 200_000])
    ap.add_argument("--d", type=int, default=90)
    ap.add_argument("--m", type=int, default=1000)
    ap.add_argument("--selection", default="greedy")
    ap.add_argument("--threads", default="all", help='"all" or a thread count')
    args = ap.parse_args()
    print(
        f"# greedy_select, selection={args.selection}, d={args.d}, M={args.m}, "
        f"threads={args.threads} ({os.cpu_count()} cpus), "
        f"{platform.processor() or platform.machine()}"
    )
    head = (
        f"{'N':>9} {'M':>5} {'time s':>9} {'peak GiB':>9} {'before GiB':>10} "
        f"{'8NM GiB':>8} {'mean res':>10} {'max res':>10}"
    )
    print(head)
    rows = []
    for n in args.sizes:
        r = run(n, args.d, args.m, args.selection, args.threads)
        rows.append(r)
        gib = 1024.0**3
        print(
            f"{r['n']:>9} {r['m']:>5} {r['seconds']:>9.2f} {r['peak'] / gib:>9.2f} "
            f"{r['before'] / gib:>10.2f} {8 * r['n'] * r['m'] / gib:>8.2f} "
            f"{r['mean']:>10.3e} {r['max']:>10.3e}",
            flush=True,
        )
    if len(rows) >= 2:
        import math

        a, b = rows[-2], rows[-1]
        k = math.log(b["seconds"] / a["seconds"]) / math.log(b["n"] / a["n"])
        print(f"# time growth exponent in N between the two largest sizes: {k:.2f}")


if __name__ == "__main__":
    main()
