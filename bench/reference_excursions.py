"""The clean joints the spike cells' robust path flags, and what the clean reference holds there.

The gaps evaluation counts a flag on a joint it did not spike as a false one, and measures the
output against the clean take. This script runs the evaluation's spike cells (draw 0: the
evaluation's own seeds) with gkpca's robust path, with and without the take's rig
(``pose_parents``), and prints every clean joint flagged, with the clean reference's distance
to its cubic prediction from the frames around it (the detector's prediction) at that frame,
in mm and over the joint's median over the take. A one-frame excursion many times the median
is in the reference itself (a glitch of the capture, or a real one-frame turn), not noise.

Usage: ``python bench/reference_excursions.py [cases]`` (indices into the evaluation's cases,
comma-separated; default all). Reads the clips from ``$GKPCA_DATA`` (default
``../shared/data``).
"""

from __future__ import annotations

import os
import sys

import numpy as np

import gkpca
from gkpca.evaluation.gaps import GapConfig, _bone_joints, _robust, spike_take
from gkpca.evaluation.protocol import cases_from_data

CUBIC = np.array([-1 / 6, 2 / 3, 2 / 3, -1 / 6])


def cubic_residual(X: np.ndarray) -> np.ndarray:
    """Per frame and joint, the distance to the cubic through frames t-2, t-1, t+1, t+2
    (NaN on the first and last two frames)."""
    n = len(X)
    P = CUBIC[0] * X[:-4] + CUBIC[1] * X[1:-3] + CUBIC[2] * X[3:-1] + CUBIC[3] * X[4:]
    out = np.full((n, X.shape[1] // 3), np.nan)
    out[2:-2] = np.linalg.norm((X[2:-2] - P).reshape(n - 4, -1, 3), axis=2)
    return out


def main(argv: list[str]) -> int:
    cfg = GapConfig()
    cases, _ = cases_from_data(os.environ.get("GKPCA_DATA", "../shared/data"), cfg.base)
    want = range(len(cases)) if not argv else [int(a) for a in argv[0].split(",")]
    for ci in want:
        case = cases[ci]
        m = gkpca.MotionDenoiser(fps=case.train.fps, **dict(cfg.base.default_params))
        m.fit(case.train.poses)
        res = cubic_residual(case.test) * case.mm_per_unit
        med = np.nanmedian(res, axis=0)
        for si, swaps in enumerate(cfg.spike_swaps):
            _, Xs, smask = spike_take(case, ci, si, cfg, _bone_joints(case))
            n = len(Xs)
            spiked = smask.reshape(n, -1, 3).any(axis=2)
            for rig in (None, case.layout.pose_parents):
                _, info = _robust(m, Xs, rig)
                f = np.asarray(info.outliers, bool).reshape(n, -1, 3).any(axis=2)
                label = f"{case.name}, swaps {swaps:g}, {'rig' if rig is not None else 'no rig'}"
                clean = [(t, g) for t, g in zip(*np.nonzero(f & ~spiked), strict=True)]
                print(f"{label}: {len(clean)} clean joints flagged")
                for t, g in clean:
                    print(
                        f"    frame {t} joint {g} ({case.layout.pose_columns[3 * g][:-2]}): "
                        f"reference {res[t, g]:.1f} mm off its cubic, {res[t, g] / med[g]:.0f} x "
                        f"its median {med[g]:.2f} mm"
                    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
