"""The user's path through the command line: gkpca fit on one clip with the defaults, gkpca noise
(written as BVH), gkpca denoise, error against the clean clip over the noisy file's error.
Run as GKPCA_DATA=DIR python bench/user_path.py [SEEDS]; the model and the noisy and de-noised
files go to a temporary folder, removed at the end. SEEDS: comma-separated noise seeds
(default 1); with more than one, each seed's figure is printed and then the range over them.
For the first seed it also prints the best zero-lag Butterworth low-pass of the noisy file (the
cutoff picked with the clean clip, 40 cutoffs)."""

import os
import subprocess
import sys
import tempfile

import numpy as np

from gkpca import mocap, temporal


def _mse(A, B):
    return float(np.mean(np.sum((A - B) ** 2, 1)))


D = os.environ.get("GKPCA_DATA", "../shared/data")


def run(*a):
    subprocess.run([sys.executable, "-m", "gkpca", "-q", *a], check=True, capture_output=True)


SEEDS = [int(s) for s in (sys.argv[1] if len(sys.argv) > 1 else "1").split(",")]
TMP = tempfile.TemporaryDirectory()
MODEL, NOISY, OUT = (os.path.join(TMP.name, f) for f in ("m.gkpca", "n.bvh", "c.bvh"))

for name, train, test in [
    ("CMU walk", f"{D}/cmu/35_01.bvh", f"{D}/cmu/35_02.bvh"),
    (
        "Bandai walk",
        f"{D}/bandai/dataset-1_walk-left_normal_001.bvh",
        f"{D}/bandai/dataset-1_walk_happy_001.bvh",
    ),
]:
    run("fit", train, "-o", MODEL)
    clean = mocap.load(test).poses
    sd = float(mocap.load(train).poses.std(0).mean())
    for lv in (0.02, 0.5):
        ratios = []
        for seed in SEEDS:
            run("noise", test, "--std", str(lv * sd), "--seed", str(seed), "-o", NOISY)
            run("denoise", NOISY, "-m", MODEL, "-o", OUT)
            noisy = mocap.load(NOISY)
            N = noisy.poses
            C = mocap.load(OUT).poses
            ratios.append(_mse(C, clean) / _mse(N, clean))
            print(f"{name} {lv} x sd, seed {seed}: error/noisy = {ratios[-1]:.3f}", flush=True)
            if seed == SEEDS[0]:
                bw = min(
                    (_mse(temporal.butterworth(N, noisy.fps, fc), clean) / _mse(N, clean), fc)
                    for fc in np.geomspace(0.5, noisy.fps / 2.2, 40)
                )
                print(f"  best Butterworth: error/noisy = {bw[0]:.3f} at {bw[1]:.1f} Hz")
        if len(ratios) > 1:
            lo, hi = min(ratios), max(ratios)
            print(f"{name} {lv} x sd: {lo:.3f} to {hi:.3f} over {len(ratios)} seeds")
TMP.cleanup()
