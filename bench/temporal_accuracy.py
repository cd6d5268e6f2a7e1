"""Accuracy of ``gkpca.estimate_noise`` and agreement of ``gkpca.temporal`` with scipy.

1. For every shared clip (``$GKPCA_DATA``: CMU 120 fps BVH/AMC, Bandai-Namco 30 fps BVH)
   and noise levels from 0.02 to 1.5 × sd (sd = mean per-coordinate std of the clip's
   poses), i.i.d. Gaussian noise is added in pose space (10 seeds) and the estimate divided
   by the truth: the median over coordinates and seeds, and the smallest and largest
   per-coordinate ratio. Also the clip's own high-frequency level (the estimate on the clean
   clip, × sd).
2. The largest difference to scipy (``butter`` + ``sosfiltfilt``, ``savgol_filter``,
   ``ndimage.gaussian_filter1d``) over a parameter grid, relative to the signal's largest
   absolute value (needs scipy).
3. Winter's cutoff against the best cutoff (error-minimising, on a grid) of the same
   zero-lag order-2 filter.

Usage: ``python bench/temporal_accuracy.py [--seeds 10] [--section noise|scipy|winter]``
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

import gkpca
from gkpca import mocap, temporal

LEVELS = (0.02, 0.03, 0.05, 0.07, 0.1, 0.15, 0.25, 0.5, 1.0, 1.5)


def clips() -> list[tuple[str, np.ndarray, float]]:
    root = Path(
        os.environ.get("GKPCA_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data")
    )
    files = sorted((root / "cmu").glob("*.bvh")) + sorted((root / "cmu").glob("*.amc"))
    files += sorted((root / "bandai").glob("*.bvh"))
    out = []
    for f in files:
        m = mocap.load(f)
        out.append((f.name, m.poses, 1.0 / m.frame_time))
    return out


def noise_section(seeds: int) -> None:
    print("| clip | fps | frames | own HF level (× sd) | " + " | ".join(f"{v:g}" for v in LEVELS))
    print("|---|---:|---:|---:|" + "---|" * len(LEVELS))
    for name, P, fps in clips():
        sd = P.std(0).mean()
        own = float(np.median(gkpca.estimate_noise(P, fps=fps))) / sd
        cells = []
        for lv in LEVELS:
            r = []
            for seed in range(seeds):
                rng = np.random.default_rng(seed)
                s = lv * sd
                r.append(gkpca.estimate_noise(P + rng.normal(0, s, P.shape), fps=fps) / s)
            r = np.array(r)
            cells.append(f"{np.median(r):.2f} [{r.min():.2f}, {r.max():.2f}]")
        print(f"| {name} | {fps:.0f} | {len(P)} | {own:.3f} | " + " | ".join(cells))


def scipy_section() -> None:
    import scipy.ndimage as nd
    import scipy.signal as ss

    rng = np.random.default_rng(0)
    X = np.cumsum(rng.normal(size=(400, 6)), axis=0)
    rel = lambda a, b: float(np.abs(a - b).max() / np.abs(b).max())  # noqa: E731
    worst_sos = worst_bw = 0.0
    for order in range(1, 9):
        for fc in (0.5, 3.0, 6.0, 20.0, 45.0, 59.0):
            sos = ss.butter(order, fc, fs=120.0, output="sos")
            worst_sos = max(
                worst_sos, float(np.abs(gkpca._core.butter_sos(order, fc, 120.0) - sos).max())
            )
            worst_bw = max(
                worst_bw,
                rel(temporal.butterworth(X, 120.0, fc, order), ss.sosfiltfilt(sos, X, axis=0)),
            )
    worst_sg = {}
    for w in (3, 5, 7, 9, 11, 15, 21, 31, 51, 101):
        for p in range(0, min(w, 7)):
            d = rel(temporal.savgol(X, w, p), ss.savgol_filter(X, w, p, axis=0))
            key = "window <= 31, polyorder <= 5" if (w <= 31 and p <= 5) else "larger"
            worst_sg[key] = max(worst_sg.get(key, 0.0), d)
    worst_g = max(
        rel(temporal.gaussian(X, s), nd.gaussian_filter1d(X, s, axis=0))
        for s in (0.3, 1.0, 2.5, 7.0, 50.0, 300.0)
    )
    print(f"butter sos coefficients, orders 1-8, 6 cutoffs: max abs diff {worst_sos:.1e}")
    print(f"sosfiltfilt(butter): max rel diff {worst_bw:.1e}")
    for k, v in worst_sg.items():
        print(f"savgol_filter ({k}): max rel diff {v:.1e}")
    print(f"gaussian_filter1d, sigma 0.3-300: max rel diff {worst_g:.1e}")


def winter_section() -> None:
    print("| clip | level | Winter cutoff (Hz) | its error / noise | best cutoff | best error |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, P, fps in clips():
        sd = P.std(0).mean()
        for lv in (0.02, 0.1, 0.5):
            s = lv * sd
            N = P + np.random.default_rng(0).normal(0, s, P.shape)
            err = lambda Y: float(np.sqrt(np.mean((Y - P) ** 2))) / s  # noqa: E731, B023
            grid = np.linspace(0.5, 0.9 * fps / 2, 40)
            errs = [err(temporal.butterworth(N, fps, f)) for f in grid]
            fc = temporal.winter_cutoff(N, fps)
            best = int(np.argmin(errs))
            e_w = err(temporal.butterworth(N, fps, fc))
            print(
                f"| {name} | {lv:g} | {fc:.1f} | {e_w:.2f} | {grid[best]:.1f} | {errs[best]:.2f} |"
            )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--section", choices=("noise", "scipy", "winter"), action="append")
    a = ap.parse_args()
    for sec in a.section or ["noise", "scipy", "winter"]:
        {"noise": lambda: noise_section(a.seeds), "scipy": scipy_section, "winter": winter_section}[
            sec
        ]()
        print()


if __name__ == "__main__":
    main()
