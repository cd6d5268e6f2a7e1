"""Use the Rust crate: save a model from Python, de-noise with the crate's ``denoise``
example (``rust/gkpca/examples/denoise.rs``), and check it equals Python's result.

    python examples/rust_crate.py              (needs cargo; run from the repository)

The engine is the pure-Rust crate ``rust/gkpca`` (no Python); model files are the same
format on both sides. In your own Rust program::

    let model = gkpca::Model::load(path)?;
    let out = model.denoise(poses.view())?;  // out.poses, out.converged, out.flagged

(see ``rust/gkpca/README.md`` and ``cargo doc -p gkpca --open``). The other examples in
``rust/gkpca/examples`` fit a model (``fit.rs``) and time greedy selection
(``select_scale.rs``).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

import gkpca
from gkpca import mocap

REPO = Path(__file__).resolve().parent.parent


def main() -> int:
    train = mocap.procedural.generate("walking", n_frames=240, seed=0).poses
    clean = mocap.procedural.generate("walking", n_frames=120, seed=1).poses
    noisy = clean + np.random.default_rng(0).normal(0.0, 0.5, clean.shape)
    est = gkpca.GreedyKernelPCADenoiser(n_components=16, random_state=0).fit(train)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        est.save(d / "walk.gkpca")
        np.save(d / "noisy.npy", noisy)
        cmd = [
            "cargo",
            "run",
            "--quiet",
            "--release",
            "-p",
            "gkpca",
            "--example",
            "denoise",
            "--",
            str(d / "walk.gkpca"),
            str(d / "noisy.npy"),
            str(d / "out.npy"),
        ]
        print(" ".join(cmd[:9]), "-- MODEL IN.npy OUT.npy")
        subprocess.run(cmd, cwd=REPO, check=True)
        rust = np.load(d / "out.npy")
    python = est.denoise(noisy)
    diff = float(np.max(np.abs(rust - python)))
    print(
        f"Rust de-noised MSE {gkpca.mean_squared_error(rust, clean):.4f}; "
        f"max |Rust - Python| = {diff:.3g}"
    )
    return 0 if diff <= 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main())
