"""Gap cells of the gaps evaluation over more noise seeds than the evaluation's one.

``gkpca evaluate --section gaps`` draws each gap cell once (its seed is in gaps.csv). This
script repeats the same cells (same cases, models, noise level and gap layout) with the
evaluation's seed and ``extra`` more (seed + 1000 k), and prints the default fill's
filled-coordinate RMSE over the cubic spline's, with the run time and the chosen fills, so
a change in the gap fill can be judged on more than one draw.

Usage: ``python bench/gap_seeds.py [cases] [cells] [extra] [candidates]``, e.g.
``python bench/gap_seeds.py 0,1,2,3 0,1,2 1`` (cases and cells: indices into the
evaluation's lists, comma-separated; candidates: fill names each also run alone).
Reads the clips from ``$GKPCA_DATA`` (default ``../shared/data``).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

import gkpca
from gkpca._missing import fill_choice
from gkpca.evaluation.fill import fill_spline
from gkpca.evaluation.gaps import GapConfig, _bone_joints, gap_take
from gkpca.evaluation.protocol import cases_from_data


def _ints(arg: str | None, n: int) -> list[int]:
    return list(range(n)) if arg is None else [int(a) for a in arg.split(",")]


def main(argv: list[str]) -> int:
    cfg = GapConfig()
    cases, _ = cases_from_data(os.environ.get("GKPCA_DATA", "../shared/data"), cfg.base)
    want_cases = _ints(argv[0] if argv else None, len(cases))
    want_cells = _ints(argv[1] if len(argv) > 1 else None, len(cfg.gap_cells))
    extra = int(argv[2]) if len(argv) > 2 else 0
    alone = argv[3].split(",") if len(argv) > 3 else []
    models: dict[str, gkpca.MotionDenoiser] = {}
    for ci in want_cases:
        case = cases[ci]
        if case.train.key not in models:
            models[case.train.key] = gkpca.MotionDenoiser(fps=case.train.fps).fit(case.train.poses)
        m = models[case.train.key]
        joints = _bone_joints(case)
        for gi in want_cells:
            length, whole, _ = cfg.gap_cells[gi]
            for k in range(1 + extra):
                _, _, Xg, mask = gap_take(case, ci, gi, cfg, joints, draw=k)

                def rmse(
                    A: np.ndarray, mask: np.ndarray = mask, clean: np.ndarray = case.test
                ) -> float:
                    return float(np.sqrt(np.mean((A - clean)[mask] ** 2)))

                spline = rmse(fill_spline(Xg))
                t0 = time.perf_counter()
                Z = m.denoise(Xg)
                secs = time.perf_counter() - t0
                chosen = [f.method for f in m.denoise_info_.fill_methods]
                res = {"default": round(rmse(Z) / spline, 3)}
                for name in alone:
                    with fill_choice((name,)):
                        res[name] = round(rmse(m.denoise(Xg)) / spline, 3)
                kind = "whole frames" if whole else "one joint"
                print(
                    f"{case.name:26s} {length:4d} fr {kind:12s} seed+{1000 * k:<5d} "
                    f"{res} {secs:.1f} s {chosen}",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
