"""The user's path through the command line: gkpca fit on one clip with the defaults, gkpca noise
(written as BVH), gkpca denoise, error against the clean clip over the noisy file's error.
Run in a scratch folder: GKPCA_DATA=DIR python bench/user_path.py (writes m.gkpca, n.bvh, c.bvh)."""

import os
import subprocess
import sys

import numpy as np

from gkpca import mocap


def _mse(A, B):
    return float(np.mean(np.sum((A - B) ** 2, 1)))


D = os.environ.get("GKPCA_DATA", "../shared/data")


def run(*a):
    subprocess.run([sys.executable, "-m", "gkpca", "-q", *a], check=True, capture_output=True)


for name, train, test in [
    ("CMU walk", f"{D}/cmu/35_01.bvh", f"{D}/cmu/35_02.bvh"),
    (
        "Bandai walk",
        f"{D}/bandai/dataset-1_walk-left_normal_001.bvh",
        f"{D}/bandai/dataset-1_walk_happy_001.bvh",
    ),
]:
    run("fit", train, "-o", "m.gkpca")
    clean = mocap.load(test).poses
    sd = float(mocap.load(train).poses.std(0).mean())
    for lv in (0.02, 0.5):
        run("noise", test, "--std", str(lv * sd), "--seed", "1", "-o", "n.bvh")
        run("denoise", "n.bvh", "-m", "m.gkpca", "-o", "c.bvh")
        N = mocap.load("n.bvh").poses
        C = mocap.load("c.bvh").poses
        print(f"{name} {lv} x sd: error/noisy = {_mse(C, clean) / _mse(N, clean):.3f}")
