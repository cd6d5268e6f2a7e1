"""What the two tuners (:func:`gkpca.tune` and :class:`gkpca.MotionDenoiser`'s
:mod:`gkpca._tune_motion`) share: the validation split (contiguous held-out blocks, the
frames de-noised in each, the noise draw), fitting a candidate on a split, and scoring (the
seed's MSE at every noise level)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._base import BaseDenoiser, check_int
from ._estimators import DEFAULT_COMPONENTS
from ._greedy import GreedyKernelPCADenoiser, greedy_select
from .exceptions import InputError


# ------------------------------------------------------------------------------- split
def _blocks(n: int, n_splits: int, gap: int) -> list[tuple[NDArray[np.int64], NDArray[np.int64]]]:
    """Contiguous held-out blocks and the training frames of each (``gap`` frames each side
    of the block are left out of its training set)."""
    out = []
    for block in np.array_split(np.arange(n, dtype=np.int64), n_splits):
        lo, hi = int(block[0]), int(block[-1]) + 1
        keep = np.ones(n, dtype=bool)
        keep[max(0, lo - gap) : min(n, hi + gap)] = False
        out.append((np.flatnonzero(keep).astype(np.int64), block))
    return out


def _eval_rows(
    block: NDArray[np.int64], max_eval_frames: int | None, contiguous: bool = False
) -> NDArray[np.int64]:
    """The frames of a block that are de-noised: all, or ``max_eval_frames`` evenly spaced
    ones (a centred contiguous run for estimators that de-noise windows of frames)."""
    if max_eval_frames is None or block.size <= max_eval_frames:
        return block
    if contiguous:
        lo = (block.size - max_eval_frames) // 2
        return block[lo : lo + max_eval_frames]
    pick = np.linspace(0, block.size - 1, max_eval_frames).round().astype(np.int64)
    return block[np.unique(pick)]


def _runs(train: NDArray[np.int64]) -> list[int]:
    """Lengths of the contiguous runs of the (sorted) frame indices ``train``."""
    cuts = np.flatnonzero(np.diff(train) != 1) + 1
    return [int(len(r)) for r in np.split(train, cuts)]


def _unit_noise(
    rng: np.random.Generator, evals: list[NDArray[np.int64]], d: int
) -> list[NDArray[np.float64]]:
    """One standard normal draw per split (its de-noised frames x ``d``), scaled per level:
    every candidate and level sees the same noise (common random numbers make the comparison
    sharper)."""
    return [rng.standard_normal((rows.size, d)) for rows in evals]


# ------------------------------------------------------------------------------- models
def _clone(est: BaseDenoiser, **params: Any) -> Any:
    new = type(est)(**est.get_params())
    new.set_params(**params)
    seg = getattr(est, "_fit_segments", None)
    if seg is not None:  # a tuning split's training runs (see _search)
        new._fit_segments = seg
    return new


def _resolve_k(k: Any, cap: int) -> int:
    """A candidate's ``n_components`` (None: the estimator default) clipped to ``cap``."""
    if k is None:
        return min(DEFAULT_COMPONENTS, cap)
    return min(check_int(k, "n_components", 1), cap)


def _fit_fold(est: BaseDenoiser, params: dict[str, Any], A: NDArray[np.float64], k: int) -> Any:
    """Fit ``est`` with ``params`` and ``n_components=k`` on ``A``; for GKPCA, when the
    selection stops before k frames (tolerances, exhausted span), refit with k = M."""
    model = _clone(est, **params, n_components=k)
    try:
        return model.fit(A)
    except InputError:
        if not isinstance(model, GreedyKernelPCADenoiser):
            raise
        kw = model.get_params()
        sel = greedy_select(
            model._fit_rows(A)[0],
            kw["sigma"],
            n_basis=kw["n_basis"],
            fraction=kw["fraction"],
            tol=model._selection_tol(),
            tol_mean=kw["tol_mean"],
            selection=kw["selection"],
            lookahead=kw["lookahead"],
            random_state=kw["random_state"],
            kernel=kw["kernel"],
            degree=kw["degree"],
            gamma=kw["gamma"],
            coef0=kw["coef0"],
        )
        if sel.indices.size >= k:
            raise
        model.set_params(n_components=int(sel.indices.size))
        return model.fit(A)


# ------------------------------------------------------------------------------- scores
def _mse(A: NDArray[np.float64], B: NDArray[np.float64]) -> float:
    return float(np.mean(np.sum((A - B) ** 2, axis=1)))


def _denoised_levels(
    fn: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    clean: NDArray[np.float64],
    levels: list[float],
    z: NDArray[np.float64],
    windowed: bool,
) -> list[NDArray[np.float64]]:
    """``clean + level * z`` de-noised by ``fn`` at every level: one call for all levels, or
    one per level for a windowed model (the levels joined end to end would make windows
    across them)."""
    m = clean.shape[0]
    if windowed:
        return [fn(clean + std * z) for std in levels]
    Z = fn(np.concatenate([clean + std * z for std in levels]))
    return [Z[li * m : (li + 1) * m] for li in range(len(levels))]
