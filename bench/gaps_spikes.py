"""Gaps and spikes on real walking (issue 14's targets): fit ``MotionDenoiser`` on CMU 35_01,
put gaps or spikes into 35_02, and compare with the baselines.

- gaps of 30-120 frames (one joint, 3 values, each) and of 5 frames: RMS error over the
  filled values of the default (``MotionDenoiser.denoise``), of the completion alone
  (before the de-noising) and of linear / cubic-spline interpolation (scipy);
- spikes on 2 % of frames (one joint per frame moved by 10 x the noise std in each value, on
  top of Gaussian noise of that std): whole-take error of ``denoise(X, robust=True)`` against
  the best Butterworth low-pass tuned on the truth, and the detector's hit and false-alarm
  rates per joint.

Usage: ``GKPCA_DATA=/work/shared/data python bench/gaps_spikes.py [--seed 0]``
(the noise models are private helpers here until ``gkpca.noise`` has them).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

import gkpca
from gkpca import _core, _missing, mocap, temporal


def _add_gaps(
    X: np.ndarray, n_gaps: int, length: tuple[int, int], rng: np.random.Generator
) -> np.ndarray:
    """NaN over ``n_gaps`` runs of one joint each, lengths uniform in ``length``, disjoint per
    joint."""
    Y = X.copy()
    n, d = X.shape
    for _ in range(n_gaps):
        ln = int(rng.integers(length[0], length[1] + 1))
        t0 = int(rng.integers(0, n - ln))
        j = int(rng.integers(1, d // 3))  # not the root
        Y[t0 : t0 + ln, 3 * j : 3 * j + 3] = np.nan
    return Y


def _add_spikes(
    X: np.ndarray, rate: float, magnitude: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """One joint moved by ``magnitude`` (random sign per value) on ``rate`` of the frames."""
    Y = X.copy()
    n, d = X.shape
    mask = np.zeros(X.shape, bool)
    frames = rng.choice(n, max(1, int(round(rate * n))), replace=False)
    for t in frames:
        j = int(rng.integers(0, d // 3))
        Y[t, 3 * j : 3 * j + 3] += magnitude * rng.choice([-1.0, 1.0], 3)
        mask[t, 3 * j : 3 * j + 3] = True
    return Y, mask


def _spline(Y: np.ndarray, kind: str) -> np.ndarray:
    out = Y.copy()
    t = np.arange(Y.shape[0])
    for j in range(Y.shape[1]):
        m = np.isnan(Y[:, j])
        if m.any():
            if kind == "cubic":
                out[m, j] = CubicSpline(t[~m], Y[~m, j])(t[m])
            else:
                out[m, j] = np.interp(t[m], t[~m], Y[~m, j])
    return out


def _rms(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    if mask is None:
        return float(np.sqrt(np.mean((a - b) ** 2)))
    return float(np.sqrt(np.mean((a[mask] - b[mask]) ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames", type=int, default=0, help="use the first N test frames (0: all)")
    args = ap.parse_args()
    root = Path(os.environ.get("GKPCA_DATA", "../shared/data")) / "cmu"
    train = mocap.load(root / "35_01.bvh").poses
    test = mocap.load(root / "35_02.bvh").poses
    if args.frames:
        test = test[: args.frames]
    sd = float(np.mean(np.std(train, axis=0)))
    t0 = time.perf_counter()
    est = gkpca.MotionDenoiser(fps=120.0).fit(train)
    print(
        f"fit on 35_01 ({train.shape}) in {time.perf_counter() - t0:.1f} s; test 35_02 {test.shape}"
    )
    rng = np.random.default_rng(args.seed)

    print("\n## gaps (clean 35_02, RMS error over the filled values)")
    for label, n_gaps, length in (("30-120 frames", 12, (30, 120)), ("5 frames", 40, (5, 5))):
        Y = _add_gaps(test, n_gaps, length, rng)
        m = np.isnan(Y)
        t1 = time.perf_counter()
        Z = est.denoise(Y)
        dt = time.perf_counter() - t1
        C, _ = _missing.motion_fill(est, Y, False)
        e_cs = _rms(_spline(Y, "cubic"), test, m)
        e_lin = _rms(_spline(Y, "linear"), test, m)
        e = _rms(Z, test, m)
        e_c = _rms(C, test, m)
        print(
            f"{label}: {int(m.sum())} values; denoise {e:.4f} ({e / e_cs:.2f} x spline), "
            f"completion alone {e_c:.4f} ({e_c / e_cs:.2f} x), cubic spline {e_cs:.4f}, "
            f"linear {e_lin:.4f}; {dt:.1f} s"
        )

    print("\n## spikes (2 % of frames, 10 x noise std, on Gaussian noise)")
    for level in (0.02, 0.05):
        s = level * sd
        noisy = test + rng.normal(0, s, test.shape)
        X, spiked = _add_spikes(noisy, 0.02, 10 * s, rng)
        t1 = time.perf_counter()
        Z = est.denoise(X, robust=True)
        dt = time.perf_counter() - t1
        out = est.denoise_info_.outliers
        best = min(
            (_rms(temporal.butterworth(X, 120.0, cutoff=c), test), c)
            for c in (2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 12.0, 15.0, 20.0)
        )
        e = _rms(Z, test)
        jn = spiked[:, ::3]
        on = out[:, ::3]
        hit = float(on[jn].mean())
        false = float(on[~jn].mean())
        print(
            f"noise {level} x sd: whole-take RMS {e:.4f} vs best Butterworth {best[0]:.4f} "
            f"({best[1]} Hz) = {e / best[0]:.2f} x; noisy {_rms(X, test):.4f}; spiked joints "
            f"flagged {100 * hit:.1f} %, clean joints flagged {100 * false:.2f} %; {dt:.1f} s"
        )
    _ = _core


if __name__ == "__main__":
    main()
