"""Batch de-noising throughput on every shared clip: ``gkpca.denoise_files`` with one process
per core, against the same files split by hand over one process per core, and against a Dask
LocalCluster of two worker processes.

Usage::

    python bench/batch.py [--data DIR] [--repeat 3]

The clips (``$GKPCA_DATA``, default ``../shared/data``: CMU BVH, CMU AMC with their ASF, and
Bandai-Namco BVH) have three skeletons, so one GKPCA model (fraction 0.3, 32 components) is
trained per skeleton on the first 600 frames of its first clip; each skeleton's clips are one
batch. Throughput is de-noised frames per second of wall time, summed over the three batches
(model loading included, worker start-up not: the pool/cluster is started before the clock for
the cluster, and ``denoise_files`` starts its process pool itself, so that start-up is counted
against it). Every figure is the best of ``--repeat`` runs; the load average is printed
because the machine may be shared.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gkpca
from gkpca import mocap

HAND = r"""
import sys, gkpca
from gkpca import batch
model, out = sys.argv[1], sys.argv[2]
est = gkpca.load(model)
for pair in sys.argv[3:]:
    src, dst = pair.split("::")
    batch.denoise_file(est, src, dst)
"""


def clips(data: Path) -> list[Path]:
    files = sorted(p for p in data.rglob("*") if p.suffix.lower() in (".bvh", ".amc"))
    return files


def groups(files: list[Path], work: Path) -> list[tuple[Path, list[Path]]]:
    """(model, files) per skeleton (the pose vector's joint names)."""
    by: dict[tuple[str, ...], list[Path]] = {}
    for f in files:
        by.setdefault(tuple(mocap.load(f).pose_columns), []).append(f)
    out = []
    for k, fs in enumerate(by.values()):
        X = mocap.load(fs[0]).poses[:600]
        model = work / f"model{k}.gkpca"
        gkpca.GreedyKernelPCADenoiser(n_components=32, fraction=0.3, random_state=0).fit(X).save(
            model
        )
        out.append((model, fs))
    return out


def by_hand(groups_: list[tuple[Path, list[Path]]], out: Path, cores: int) -> float:
    """One process per core, each with a share of the files (largest first, round robin)."""
    t0 = time.perf_counter()
    procs = []
    for model, fs in groups_:
        order = sorted(fs, key=lambda p: -p.stat().st_size)
        shares: list[list[str]] = [[] for _ in range(cores)]
        for i, f in enumerate(order):
            shares[i % cores].append(f"{f}::{out / (f.name + '.bvh')}")
        for share in shares:
            if share:
                procs.append(
                    subprocess.Popen(
                        [sys.executable, "-c", HAND, str(model), str(out), *share],
                        env={**os.environ, "RAYON_NUM_THREADS": "1"},
                    )
                )
        for p in procs:
            if p.wait() != 0:
                raise RuntimeError("a hand-made worker failed")
        procs = []
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=os.environ.get("GKPCA_DATA", "../shared/data"))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    files = clips(Path(args.data))
    frames = sum(mocap.load(f).n_frames for f in files)
    print(f"{len(files)} clips, {frames} frames; {cores} cores; load {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        gs = groups(files, work)
        print(f"{len(gs)} skeletons: " + ", ".join(f"{len(fs)} clips" for _, fs in gs))
        best = {"batch": float("inf"), "hand": float("inf"), "dask": float("inf")}
        for r in range(args.repeat):
            t0 = time.perf_counter()
            for k, (model, fs) in enumerate(gs):
                res = gkpca.denoise_files(fs, model, work / f"b{r}_{k}", jobs=cores)
                assert not res.failed, res.failed
            best["batch"] = min(best["batch"], time.perf_counter() - t0)
            (work / f"h{r}").mkdir()
            best["hand"] = min(best["hand"], by_hand(gs, work / f"h{r}", cores))
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            print("dask not installed: no LocalCluster figure")
        else:
            with (
                LocalCluster(
                    n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None
                ) as cluster,
                Client(cluster) as client,
            ):
                for r in range(args.repeat):
                    t0 = time.perf_counter()
                    for k, (model, fs) in enumerate(gs):
                        res = gkpca.denoise_files(fs, model, work / f"d{r}_{k}", client=client)
                        assert not res.failed, res.failed
                    best["dask"] = min(best["dask"], time.perf_counter() - t0)
    print(f"load after: {os.getloadavg()}")
    hand = frames / best["hand"]
    print("| run | wall s | frames/s | of by-hand |")
    print("|---|---|---|---|")
    for name, label in (
        ("hand", f"by hand: {cores} processes, files split"),
        ("batch", f"denoise_files(jobs={cores})"),
        ("dask", "denoise_files(client=LocalCluster 2 workers)"),
    ):
        if best[name] < float("inf"):
            fps = frames / best[name]
            print(f"| {label} | {best[name]:.2f} | {fps:.0f} | {fps / hand:.3f} |")


if __name__ == "__main__":
    main()
