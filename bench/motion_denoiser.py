"""MotionDenoiser on real CMU walks, as users judge it (issue 17, item 4).

Fitted on the walking trial 35_01 (BVH, and the AMC for the AMC test), it de-noises another
trial of the same subject (35_02.bvh) and other subjects' walks (07_01.bvh, 02_02.amc) with
Gaussian noise of 0.02-1 x the training poses' mean per-coordinate sd. Reported per clip and
level: MSE per frame (the seed's C) of the noisy input, of a zero-lag Butterworth low-pass
(order 2) with the best cutoff for that clip (tuned on the test clip itself: a best case), and
of MotionDenoiser; fit time (tuning included) and de-noising throughput.

    GKPCA_DATA=/work/shared/data .venv/bin/python bench/motion_denoiser.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

import gkpca
from gkpca import mocap, temporal
from gkpca._motion_denoiser import _lowpass

LEVELS = (0.02, 0.05, 0.1, 0.25, 0.5, 1.0)
CUTOFFS = (1, 1.5, 2, 3, 4, 5, 6, 8, 10, 12, 15, 20, 25, 30, 40)
CASES = (
    ("35_01.bvh", ("35_02.bvh", "07_01.bvh")),
    ("35_01.amc", ("02_02.amc",)),
)


def mse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(np.sum((a - b) ** 2, axis=1)))


def best_butterworth(noisy: np.ndarray, clean: np.ndarray, fps: float) -> tuple[float, float]:
    best = (np.inf, 0.0)
    for c in CUTOFFS:
        if c < 0.45 * fps:
            best = min(best, (mse(clean, _lowpass(noisy, fps, c)), float(c)))
    return best


def best_temporal(noisy: np.ndarray, clean: np.ndarray, fps: float) -> tuple[float, str]:
    """The best of Butterworth, Savitzky-Golay (cubic) and Gaussian on the test clip itself."""
    e, c = best_butterworth(noisy, clean, fps)
    out = (e, f"BW {c:g} Hz")
    for s in (0.5, 1, 1.5, 2, 3, 4, 6, 8, 12):
        e = mse(clean, temporal.gaussian(noisy, sigma=s))
        if e < out[0]:
            out = (e, f"Gauss {s:g}")
    for w in (5, 7, 9, 13, 17, 21, 25, 33, 45, 61, 81):
        if w <= len(noisy):
            e = mse(clean, temporal.savgol(noisy, w, 3))
            if e < out[0]:
                out = (e, f"SG {w}")
    return out


def run(data: Path, seed: int, out=sys.stdout, **params) -> list[dict]:
    rows = []
    for train_name, tests in CASES:
        train = mocap.load(data / train_name)
        X = train.poses
        sd = float(np.mean(np.std(X, axis=0)))
        t0 = time.perf_counter()
        est = gkpca.MotionDenoiser(fps=train.fps, **params).fit(X)
        fit_s = time.perf_counter() - t0
        print(
            f"# fit on {train_name}: {len(X)} frames x {X.shape[1]}, {fit_s:.1f} s "
            f"(load {os.getloadavg()[0]:.1f})",
            file=out,
            flush=True,
        )
        for test_name in tests:
            clean = mocap.load(data / test_name).poses
            for li, lv in enumerate(LEVELS):
                rng = np.random.default_rng(seed + li)
                noisy = clean + rng.normal(0.0, lv * sd, clean.shape)
                t1 = time.perf_counter()
                Z = est.denoise(noisy)
                dt = time.perf_counter() - t1
                info = est.denoise_info_
                bw, bc = best_butterworth(noisy, clean, train.fps)
                bt, btn = best_temporal(noisy, clean, train.fps)
                e_noisy, e_md = mse(clean, noisy), mse(clean, Z)
                row = {
                    "train": train_name,
                    "test": test_name,
                    "level": lv,
                    "noisy": e_noisy,
                    "butterworth": bw,
                    "cutoff": bc,
                    "auto": e_md,
                    "auto/noisy": e_md / e_noisy,
                    "auto/bw": e_md / bw,
                    "best_temporal": bt,
                    "est_level": info.noise_level / (lv * sd),
                    "stage": info.setting["stage"],
                    "alpha": info.setting["alpha"],
                    "n_fallback": info.n_fallback,
                    "frames/s": len(noisy) / dt,
                    "fit_s": fit_s,
                }
                rows.append(row)
                print(
                    f"| {train_name} | {test_name} | {lv} | {e_noisy:.4g} | {bw:.4g} ({bc:g} Hz) "
                    f"| {bt:.4g} ({btn}) | {e_md:.4g} | {e_md / e_noisy:.3f} | {e_md / bw:.3f} | "
                    f"{e_md / bt:.3f} | "
                    f"{row['est_level']:.2f} | {row['stage']} a={row['alpha']:.2f} "
                    f"tau={info.setting['tau']} | {info.n_fallback}/{len(noisy)} | "
                    f"{row['frames/s']:.0f} |",
                    file=out,
                    flush=True,
                )
    return rows


def timing(data: Path, sizes: tuple[int, ...], out=sys.stdout) -> None:
    """Fit time (tuning included) on the first N frames of CMU boxing 13_17 (4840 frames;
    beyond that, the clip again backwards in time, then forwards), and the de-noising
    throughput on 2,000 frames of it with noise 0.25 x sd."""
    box = mocap.load(data / "13_17.amc").poses
    long = np.concatenate([box, box[::-1], box, box[::-1]])
    for n in sizes:
        X = long[:n]
        load0 = os.getloadavg()[0]
        t0, c0 = time.perf_counter(), time.process_time()
        est = gkpca.MotionDenoiser(fps=120.0).fit(X)
        fit_s, fit_cpu = time.perf_counter() - t0, time.process_time() - c0
        sd = est.train_sd_
        noisy = box[:2000] + np.random.default_rng(0).normal(0, 0.25 * sd, (2000, box.shape[1]))
        t1, c1 = time.perf_counter(), time.process_time()
        est.denoise(noisy)
        dn, cpu = time.perf_counter() - t1, time.process_time() - c1
        print(
            f"| {n} | {fit_s:.1f} | {fit_cpu:.1f} | {2000 / dn:.0f} | {2000 / cpu:.0f} | "
            f"{est.denoise_info_.setting['stage']} | "
            f"{load0:.1f} / {os.getloadavg()[0]:.1f} |",
            file=out,
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=os.environ.get("GKPCA_DATA", "../shared/data"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-fallback", action="store_true", help="MotionDenoiser(fallback=False)")
    ap.add_argument("--timing", type=int, nargs="*", help="fit-time rows for these sizes")
    args = ap.parse_args()
    params = {"fallback": False} if args.no_fallback else {}
    if args.timing:
        print(
            "| training frames | fit s | fit CPU s | de-noising frames/s | frames per CPU s | "
            "stage | load 1-min start/end |"
        )
        print("|---|---|---|---|---|---|---|")
        timing(Path(args.data) / "cmu", tuple(args.timing))
        return
    print(
        "| train | test | level | noisy | best Butterworth | best BW/SG/Gauss | MotionDenoiser "
        "| /noisy | /BW | /best temporal | est/true noise | setting | fallback | frames/s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    run(Path(args.data) / "cmu", args.seed, **params)


if __name__ == "__main__":
    main()
