"""How well the training motion could fill the evaluation's whole-frame gaps, at best.

For every gap of whole frames in the gaps evaluation's whole-frame cell, an oracle that knows
the true motion picks the training stretch of the gap's length that fits it best once each
coordinate is shifted by the straight line (or the constant) that fits the truth best, as a fill
copied from the training motion and joined to the take would be. No method that copies
training motion without time-warping it can fill better, and a real one must pick the stretch
and its join without the truth; the printed figure is that oracle's error (RMSE over the filled
coordinates) over the cubic spline's, the evaluation's ratio (target <= 0.5).

Usage: ``python bench/gap_oracle.py [cases] [draws]`` (case indices as the evaluation's,
comma-separated, default all; noise draws per case, default 1: the evaluation's own). Reads
the clips from ``$GKPCA_DATA`` (default ``../shared/data``).
"""

from __future__ import annotations

import os
import sys

import numpy as np

from gkpca.evaluation.fill import fill_spline
from gkpca.evaluation.gaps import GapConfig, _bone_joints, gap_take
from gkpca.evaluation.protocol import cases_from_data


def whole_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs ``[a, b)`` of frames with every value missing."""
    rows = np.r_[False, mask.all(axis=1), False].astype(int)
    d = np.flatnonzero(np.diff(rows))
    return list(zip(d[::2].tolist(), d[1::2].tolist(), strict=True))


def best_copy(train: np.ndarray, truth: np.ndarray, linear: bool) -> float:
    """The least squared error of ``truth`` against any training stretch of its length plus
    per-coordinate offsets (a line over the gap when ``linear``, else a constant) fitted to
    the truth."""
    n = len(truth)
    basis = np.c_[np.ones(n), np.linspace(0.0, 1.0, n)] if linear else np.ones((n, 1))
    proj = basis @ np.linalg.pinv(basis)
    windows = np.lib.stride_tricks.sliding_window_view(train, n, axis=0)  # (m, d, n)
    r = truth.T[None] - windows  # (m, d, n): what the offsets must explain
    left = r - r @ proj.T
    return float(np.min(np.sum(left**2, axis=(1, 2))))


def main(argv: list[str]) -> int:
    cfg = GapConfig()
    cases, _ = cases_from_data(os.environ.get("GKPCA_DATA", "../shared/data"), cfg.base)
    want = range(len(cases)) if not argv else [int(a) for a in argv[0].split(",")]
    draws = int(argv[1]) if len(argv) > 1 else 1
    cell = next(i for i, (_, whole, _) in enumerate(cfg.gap_cells) if whole)
    for ci in want:
        case = cases[ci]
        for k in range(draws):
            _, _, Xg, mask = gap_take(case, ci, cell, cfg, _bone_joints(case), draw=k)
            spline = fill_spline(Xg)
            runs = whole_runs(mask)
            se = {"spline": 0.0, "line": 0.0, "constant": 0.0}
            for a, b in runs:
                truth = case.test[a:b]
                se["spline"] += float(np.sum((spline[a:b] - truth) ** 2))
                se["line"] += best_copy(case.train.poses, truth, True)
                se["constant"] += best_copy(case.train.poses, truth, False)
            ratio = {key: np.sqrt(v / se["spline"]) for key, v in se.items()}
            print(
                f"{case.name}, draw {k}, gaps {runs}: oracle copy of training motion / spline "
                f"{ratio['line']:.3f} (line offsets), {ratio['constant']:.3f} (constant offsets)"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
