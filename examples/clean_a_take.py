"""Clean a take: train a de-noiser on clean motion, de-noise a noisy take, write it as BVH.

    python examples/clean_a_take.py                       # the procedural walk, noise added
    python examples/clean_a_take.py --train walk.bvh --take noisy_take.bvh -o clean.bvh

Without ``--take`` a held-out procedural take gets Gaussian noise (``--std``) and the script
prints its error before and after; with your own noisy ``--take`` there is no clean
reference, so it prints the de-noising diagnostics only. Both motions must share a skeleton.
"""

from __future__ import annotations

import argparse

import numpy as np

import gkpca
from gkpca import mocap


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train", help="clean training motion (default: procedural walk, seed 0)")
    p.add_argument("--take", help="noisy take to clean (default: procedural walk + noise)")
    p.add_argument("--std", type=float, default=0.5, help="noise std when no --take is given")
    p.add_argument("--frames", type=int, default=480, help="procedural frames")
    p.add_argument("-o", "--output", default="clean-take.bvh", help="BVH file to write")
    args = p.parse_args(argv)

    if args.train:
        train = mocap.load(args.train)
    else:
        train = mocap.procedural.generate("walking", n_frames=args.frames, seed=0)
    reference = None
    if args.take:
        take = mocap.load(args.take)
        noisy = take.poses
    else:
        take = mocap.procedural.generate("walking", n_frames=args.frames, seed=1)
        reference = take.poses
        noisy = reference + np.random.default_rng(0).normal(0.0, args.std, reference.shape)

    est = gkpca.GreedyKernelPCADenoiser(n_components=32).fit(train.poses)
    denoised = est.denoise(noisy)
    if reference is not None:
        print(f"noisy MSE {gkpca.mean_squared_error(noisy, reference):.4f}")
        print(f"de-noised MSE {gkpca.mean_squared_error(denoised, reference):.4f}")
    print(est.denoise_info_)
    take.with_poses(denoised).save(args.output)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
