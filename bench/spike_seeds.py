"""Spike cells of the gaps evaluation over more noise seeds than the evaluation's one.

``gkpca evaluate --section gaps`` draws each spike cell once (its seed is in gaps.csv). This
script repeats the same cells (same cases, default model, noise level, spike rate, magnitude
and swap fraction) with the evaluation's seed and ``extra`` more (seed + 1000 k), and prints
per cell and draw the robust path's flags (fraction of spiked joints flagged, fraction of
clean joints flagged, their counts) and its whole-take MSE per frame over the test-tuned
Butterworth's (the issue's targets: >= 95 %, <= 1 %, <= 0.5), so a change in the spike
detector can be judged on more than one draw. The last lines are the totals per cell.

Usage: ``python bench/spike_seeds.py [cases] [cells] [extra]``, e.g.
``python bench/spike_seeds.py 0,1,2,3 0,1 2`` (cases and cells: indices into the
evaluation's cases and ``GapConfig.spike_swaps``, comma-separated; default all, 2 extra).
Reads the clips from ``$GKPCA_DATA`` (default ``../shared/data``).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

import gkpca
from gkpca.evaluation.gaps import GapConfig, _bone_joints, _robust, _whole, spike_take
from gkpca.evaluation.methods import filter_runs
from gkpca.evaluation.protocol import cases_from_data


def _ints(arg: str | None, n: int) -> list[int]:
    return list(range(n)) if arg is None else [int(a) for a in arg.split(",")]


def butterworth_mse(case, X: np.ndarray, config: GapConfig) -> float:
    """The whole-take MSE of the evaluation's test-tuned Butterworth (``filter_runs``, which
    runs the filters lazily: only the Winter cutoff and this one)."""
    name = "Butterworth (test-tuned)"
    run = next(r for f, r in filter_runs(X, case.test, case.fps, config.base) if f == name)
    if run.exception is not None:
        raise run.exception
    return _whole(case, run.output.poses)["mse"]


def main(argv: list[str]) -> int:
    cfg = GapConfig()
    cases, _ = cases_from_data(os.environ.get("GKPCA_DATA", "../shared/data"), cfg.base)
    want_cases = _ints(argv[0] if argv else None, len(cases))
    want_cells = _ints(argv[1] if len(argv) > 1 else None, len(cfg.spike_swaps))
    extra = int(argv[2]) if len(argv) > 2 else 2
    models: dict[str, gkpca.MotionDenoiser] = {}
    totals: dict[str, list[float]] = {}
    for ci in want_cases:
        case = cases[ci]
        if case.train.key not in models:
            models[case.train.key] = gkpca.MotionDenoiser(
                fps=case.train.fps, **dict(cfg.base.default_params)
            ).fit(case.train.poses)
        m = models[case.train.key]
        joints = _bone_joints(case)
        for si in want_cells:
            swaps = cfg.spike_swaps[si]
            name = f"{case.name}, swaps {swaps:g}"
            for k in range(1 + extra):
                seed, Xs, smask = spike_take(case, ci, si, cfg, joints, draw=k)
                t0 = time.perf_counter()
                Z, info = _robust(m, Xs, case.layout.pose_parents)
                secs = time.perf_counter() - t0
                f = np.asarray(info.outliers, bool).reshape(len(Xs), -1, 3).any(axis=2)
                s = smask.reshape(len(Xs), -1, 3).any(axis=2)
                hit, n_s = int(f[s].sum()), int(s.sum())
                false, n_c = int(f[~s].sum()), int((~s).sum())
                mse = _whole(case, Z)["mse"]
                ratio = mse / butterworth_mse(case, Xs, cfg)
                t = totals.setdefault(name, [0, 0, 0, 0, 0.0, 0])
                t[0] += hit
                t[1] += n_s
                t[2] += false
                t[3] += n_c
                t[4] += ratio
                t[5] += 1
                print(
                    f"{name:38s} seed {seed:<7d} flagged spiked {hit:3d}/{n_s:<3d} "
                    f"({100 * hit / max(n_s, 1):5.1f}%) clean {false:3d}/{n_c:<6d} "
                    f"({100 * false / max(n_c, 1):.3f}%) mse {mse:.5g} "
                    f"robust/Butterworth {ratio:.3f} {secs:.1f} s",
                    flush=True,
                )
    print("totals over the draws:")
    for name, (hit, n_s, false, n_c, ratio, n) in totals.items():
        print(
            f"{name:38s} flagged spiked {hit:3d}/{n_s:<3d} ({100 * hit / max(n_s, 1):5.1f}%) "
            f"clean {false:3d}/{n_c:<6d} ({100 * false / max(n_c, 1):.3f}%) "
            f"mean robust/Butterworth {ratio / n:.3f} ({n} draws)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
