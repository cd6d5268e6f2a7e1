"""Train one de-noiser on every motion file of a folder and save it as a model file.

    python examples/train_on_a_folder.py FOLDER -o walk.gkpca [--method gkpca] [--tune]

Reads every ``.bvh`` and ``.amc`` (with its ``.asf``) in FOLDER; files whose skeleton differs
from the first one's are skipped with a message (one model serves one skeleton). Without a
FOLDER it writes three procedural walks into a temporary folder and trains on those. The
model de-noises with ``gkpca.load(path).denoise(poses)`` or ``gkpca denoise``.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

import gkpca
from gkpca import mocap


def load_folder(folder: Path) -> tuple[np.ndarray, list[str]]:
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".bvh", ".amc"))
    if not files:
        raise SystemExit(f"{folder}: no .bvh or .amc files")
    poses, used, columns = [], [], None
    for path in files:
        motion = mocap.load(path)
        if columns is None:
            columns = motion.pose_columns
        if motion.pose_columns != columns:
            print(f"skipping {path.name}: another skeleton than {used[0]}")
            continue
        poses.append(motion.poses)
        used.append(path.name)
    return np.concatenate(poses), used


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folder", nargs="?", help="folder of motion files (default: procedural)")
    p.add_argument("-o", "--output", default="folder.gkpca", help="model file to write")
    p.add_argument("--method", choices=("pca", "kpca", "gkpca"), default="gkpca")
    p.add_argument("--tune", action="store_true", help="choose the setting with gkpca.tune")
    args = p.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.folder) if args.folder else Path(tmp)
        if not args.folder:
            for seed in range(3):
                take = mocap.procedural.generate("walking", n_frames=200, seed=seed)
                take.save(folder / f"walk_{seed}.bvh")
        X, used = load_folder(folder)
    print(f"training on {len(X)} frames x {X.shape[1]} values from {len(used)} files")
    est = {
        "pca": gkpca.PCADenoiser(),
        "kpca": gkpca.KernelPCADenoiser(),
        "gkpca": gkpca.GreedyKernelPCADenoiser(fraction=0.3),
    }[args.method]
    if args.tune:
        est = gkpca.tune(est, X, noise_std=0.5 * float(np.mean(np.std(X, axis=0))))
        print(f"tuned: {est.best_params_}")
    else:
        est.fit(X)
    est.save(args.output)
    print(f"wrote {args.output} ({type(est).__name__}, {est.n_components_} components)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
