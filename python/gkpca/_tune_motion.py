"""The tuning behind :class:`gkpca.MotionDenoiser`: one pass over held-out blocks of the
training motion, every noise rung of the ladder at once.

Per held-out block (models fitted on the rest, windows never across the join) and per
(window, sigma), one greedy KPCA model with the largest k serves every smaller k (its leading
axes); every noise level is de-noised with every k and pre-image weight, and the de-noised
motion is also low-passed with every after-stage cutoff. The temporal stage alone is scored
with every cutoff. The held-out blocks see one standard normal draw, scaled per level.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._greedy import GreedyKernelPCADenoiser
from ._motion_grid import (
    AFTER_FRACTIONS,
    CUTOFF_FRACTIONS,
    FALLBACK_FACTOR,
    FALLBACK_QUANTILE,
    K_LADDER,
    LAMBDAS,
    LEVELS,
    SIGMA_FACTORS,
    WINDOWS,
    _lowpass,
    _median_window_distance,
)
from ._tune_common import _blocks, _denoised_levels, _eval_rows, _fit_fold, _runs, _unit_noise
from ._windows import window_counts


def _per_frame(fse: NDArray[np.float64], n: int, w: int) -> NDArray[np.float64]:
    per = np.zeros(n)
    for j in range(w):
        per[j : j + fse.size] += fse
    return per / window_counts(n, w)


def _level_mse(clean: NDArray[np.float64], Z: NDArray[np.float64], L: int) -> NDArray[np.float64]:
    """MSE per level of ``Z`` (rows x L*d, the levels side by side) against ``clean``."""
    n, d = clean.shape
    E = Z.reshape(n, L, d) - clean[:, None, :]
    return np.asarray(np.mean(np.sum(E * E, axis=2), axis=0))


def _denoise_levels(
    model: GreedyKernelPCADenoiser,
    clean: NDArray[np.float64],
    z: NDArray[np.float64],
    levels: list[float],
    k: int,
    w: int,
) -> NDArray[np.float64]:
    """Every level de-noised with ``k`` axes, the levels side by side (rows x L*d); one
    engine call for all levels per frame, one per level for windows."""
    fn = lambda B: model._denoise_prefix(B, k)  # noqa: E731
    return np.hstack(_denoised_levels(fn, clean, levels, z, w > 1))


def tune_rungs(
    A: NDArray[np.float64], sd: float, p: dict[str, Any]
) -> tuple[list[dict[str, Any]], list[GreedyKernelPCADenoiser]]:
    """Tune every rung on ``A``; return the rungs and the kernel models (fitted on ``A``)."""
    n, d = A.shape
    fps = float(p["fps"])
    levels = [f * sd for f in LEVELS]
    folds = _blocks(n, p["n_splits"], 0)
    rng = np.random.default_rng(p["seed"])
    evals = [_eval_rows(block, p["max_eval_frames"], True) for _, block in folds]
    unit = _unit_noise(rng, evals, d)
    block = min(r.size for r in evals)
    nyq = 0.45 * fps
    cutoffs = [f * fps for f in CUTOFF_FRACTIONS if f * fps < nyq]
    afters = [f * fps for f in AFTER_FRACTIONS if f * fps < nyq]
    windows = [w for w in WINDOWS if w == 1 or 4 * w <= block]
    sig_of = {w: _median_window_distance(A, w) for w in windows}
    L, S = len(levels), len(folds)
    # temporal stage alone
    mse_t = np.zeros((L, len(cutoffs), S))
    mse_noisy = np.zeros((L, S))
    for s, (rows, z) in enumerate(zip(evals, unit, strict=True)):
        clean = A[rows]
        noisy = np.hstack([clean + lv * z for lv in levels])  # levels side by side
        mse_noisy[:, s] = _level_mse(clean, noisy, L)
        for ci, c in enumerate(cutoffs):
            mse_t[:, ci, s] = _level_mse(clean, _lowpass(noisy, fps, c), L)
    # kernel candidates: (window, sigma index, k, lambda, after cutoff or None)
    cands: list[tuple[int, int, int, float, float | None]] = []
    index: dict[tuple[int, int, int, float, float | None], int] = {}
    scores: dict[int, NDArray[np.float64]] = {}
    fold_models: dict[tuple[int, int, int], GreedyKernelPCADenoiser] = {}
    for s, ((train, _), rows, z) in enumerate(zip(folds, evals, unit, strict=True)):
        clean = A[rows]
        lengths = _runs(train)
        for w in windows:
            n_win = sum(max(0, r - w + 1) for r in lengths)
            nb = min(p["n_basis"], n_win)
            kmax = min(max(K_LADDER), nb)
            for si, f in enumerate(SIGMA_FACTORS):
                est = GreedyKernelPCADenoiser(
                    n_basis=nb,
                    fraction=None,
                    sigma=f * sig_of[w],
                    window=w,
                    random_state=p["seed"],
                    n_jobs=p["n_jobs"],
                )
                if len(lengths) > 1 and w > 1:
                    est._fit_segments = list(lengths)
                model = _fit_fold(est, {}, A[train], kmax)
                fold_models[(s, w, si)] = model
                have = int(model.n_components_)
                for lam in LAMBDAS:
                    model.set_params(preimage_lambda=lam)
                    done: dict[int, NDArray[np.float64]] = {}
                    for k in K_LADDER:
                        ke = min(k, have)
                        if ke not in done:
                            done[ke] = _denoise_levels(model, clean, z, levels, ke, w)
                        outs = done[ke]  # (rows, L * d): the levels side by side
                        for after in [None, *afters]:
                            key = (w, si, k, lam, after)
                            if key not in index:
                                index[key] = len(cands)
                                cands.append(key)
                                scores[index[key]] = np.full((L, S), np.nan)
                            zz = outs if after is None else _lowpass(outs, fps, after)
                            scores[index[key]][:, s] = _level_mse(clean, zz, L)
    # choose per rung
    rungs: list[dict[str, Any]] = []
    picks: list[tuple[int, int, int, float, float | None] | None] = []
    for li, lv in enumerate(levels):
        mt = mse_t[li].mean(axis=1)
        ci = int(np.argmin(mt))
        best_c, best_v = None, np.inf
        for ci2, key in enumerate(cands):
            v = scores[ci2][li]
            if np.isnan(v).any():  # a candidate some fold could not hold (k clipped)
                continue
            m = float(v.mean())
            if m < best_v:
                best_c, best_v = key, m
        picks.append(best_c)
        rungs.append(
            {
                "level": LEVELS[li],
                "noise_std": lv,
                "cutoff_hz": cutoffs[ci],
                "mse_temporal": float(mt[ci]),
                "mse_noisy": float(mse_noisy[li].mean()),
                "mse_kernel": best_v,
            }
        )
    # kernel models on all of A: one per (window, sigma) used, with the largest k it needs
    need: dict[tuple[int, int], int] = {}
    for key in picks:
        if key is not None:
            need[(key[0], key[1])] = max(need.get((key[0], key[1]), 0), key[2])
    models: list[GreedyKernelPCADenoiser] = []
    model_of: dict[tuple[int, int], int] = {}
    for (w, si), kmax in need.items():
        nb = min(p["n_basis"], n - w + 1)
        est = GreedyKernelPCADenoiser(
            n_basis=nb,
            fraction=None,
            sigma=SIGMA_FACTORS[si] * sig_of[w],
            window=w,
            random_state=p["seed"],
            n_jobs=p["n_jobs"],
        )
        model_of[(w, si)] = len(models)
        models.append(_fit_fold(est, {}, A, min(kmax, nb)))
    # fallback thresholds from the held-out frames' feature-space distances
    for li, (rung, key) in enumerate(zip(rungs, picks, strict=True)):
        if key is None:
            rung.update(model=None, threshold=None, mse_kernel=None)
            continue
        w, si, k, lam, after = key
        qs = []
        for s, (rows, z) in enumerate(zip(evals, unit, strict=True)):
            m = fold_models[(s, w, si)]
            noisy = A[rows] + levels[li] * z
            fse = m.feature_space_error(noisy, n_components=min(k, m.n_components_))
            qs.append(float(np.quantile(_per_frame(fse, rows.size, w), FALLBACK_QUANTILE)))
        mi = model_of[(w, si)]
        rung.update(
            model=mi,
            window=w,
            sigma=float(SIGMA_FACTORS[si] * sig_of[w]),
            n_components=int(min(k, models[mi].n_components_)),
            preimage_lambda=float(lam),
            after_cutoff_hz=None if after is None else float(after),
            threshold=float(FALLBACK_FACTOR * max(qs)),
        )
    return rungs, models
