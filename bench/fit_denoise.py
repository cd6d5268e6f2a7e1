"""Fit and de-noise timing on CMU boxing 13_17 (the foundation issue's figure).

Trains KernelPCADenoiser (k=32, sigma = median distance) on every frame of 13_17, then
de-noises 1000 noisy frames (Gaussian noise, std 0.5 per value, seed 0). Prints one table row
per method. Reads the data from $GKPCA_DATA/cmu (default ../shared/data/cmu).

Usage: python bench/fit_denoise.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

import gkpca
from gkpca import mocap


def data_dir() -> Path:
    env = os.environ.get("GKPCA_DATA")
    root = Path(env) if env else Path(__file__).resolve().parents[2] / "shared" / "data"
    return root / "cmu"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--n-components", type=int, default=32)
    args = ap.parse_args()
    X = mocap.load(data_dir() / "13_17.amc").poses
    rng = np.random.default_rng(0)
    idx = np.sort(rng.choice(len(X), 1000, replace=False))
    noisy = X[idx] + rng.normal(0.0, 0.5, (1000, X.shape[1]))
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.system()}")
    print(f"train {X.shape[0]} x {X.shape[1]}, de-noise {noisy.shape[0]}, k={args.n_components}")
    print(f"{'method':<8} {'fit s':>8} {'denoise s':>10} {'noisy mse':>10} {'mse':>8} {'iters':>6}")
    makers = [
        ("PCA", lambda: gkpca.PCADenoiser(n_components=args.n_components)),
        ("KPCA", lambda: gkpca.KernelPCADenoiser(n_components=args.n_components)),
    ]
    if hasattr(gkpca, "GreedyKernelPCADenoiser"):
        makers.append(
            ("GKPCA", lambda: gkpca.GreedyKernelPCADenoiser(n_components=args.n_components))
        )
    for name, make in makers:
        fits, dens = [], []
        for _ in range(args.repeat):
            est = make()
            t0 = time.perf_counter()
            est.fit(X)
            t1 = time.perf_counter()
            Z = est.denoise(noisy)
            t2 = time.perf_counter()
            fits.append(t1 - t0)
            dens.append(t2 - t1)
        info = getattr(est, "denoise_info_", None)
        iters = f"{info.n_iter.mean():.1f}" if info is not None else "-"
        print(
            f"{name:<8} {min(fits):>8.3f} {min(dens):>10.3f} "
            f"{gkpca.mean_squared_error(noisy, X[idx]):>10.3f} "
            f"{gkpca.mean_squared_error(Z, X[idx]):>8.3f} {iters:>6}"
        )


if __name__ == "__main__":
    main()
