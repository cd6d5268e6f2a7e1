"""Tuning a de-noiser on its training motion only, the way the seed tunes sigma and k.

:func:`tune` adds Gaussian noise of a given standard deviation to held-out contiguous blocks
of the training motion, de-noises each block with a model fitted on the rest of the motion,
scores the seed's cost ``C = 1/N sum_i |x_i - x^_i|^2`` against the clean block, and refits
the best setting on the whole motion. No test data is involved at any point.

Speed: the candidates that differ only in ``n_components`` share one fit per held-out block
(the largest k is fitted; smaller k use the leading axes of the same eigendecomposition, and
for GKPCA the same greedy selection), and several noise levels can share every fit
(:func:`tune_levels`).

Examples
--------
>>> import numpy as np
>>> from gkpca import PCADenoiser
>>> from gkpca import tune
>>> rng = np.random.default_rng(0)
>>> X = rng.normal(size=(300, 3)) @ rng.normal(size=(3, 10))  # rank 3
>>> best = tune(PCADenoiser(), X, noise_std=0.3, random_state=0)
>>> best.best_params_["n_components"], best.best_params_["window"]
(3, 1)
"""

from __future__ import annotations

import itertools
import numbers
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._base import BaseDenoiser, check_array, check_float, check_int, median_distance
from ._estimators import KernelPCADenoiser, PCADenoiser
from ._greedy import GreedyKernelPCADenoiser
from ._tune_common import (
    _blocks,
    _clone,
    _denoised_levels,
    _eval_rows,
    _fit_fold,
    _mse,
    _resolve_k,
    _runs,
    _unit_noise,
)
from ._windows import stack_windows
from .exceptions import InputError

__all__ = [
    "tune",
    "tune_levels",
    "default_param_grid",
    "SIGMA_FACTORS",
    "K_LADDER",
    "WINDOWS",
    "PREIMAGE_SIGMA_FACTORS",
    "PREIMAGE_ALPHAS",
]

#: Default sigma grid, as multiples of the median pairwise distance of the training poses:
#: steps of sqrt(2) from 0.25 to 4, plus 8 (real motion tunes to both ends of 0.25-4: boxing
#: at low noise near 4, walking at high noise near 0.25; below 0.25 the fixed point needs
#: many more iterations, and CMU walking at 1.5 sd noise did not pick 0.125 when offered).
SIGMA_FACTORS: tuple[float, ...] = tuple(float(2.0**e) for e in np.arange(-2.0, 2.01, 0.5)) + (8.0,)

#: Default ``n_components`` values (those above the training-set bound are dropped).
K_LADDER: tuple[int, ...] = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512)

# The fast path: an estimator that provides ``_denoise_prefix(X, n_components)`` (de-noising
# with the first ``n_components`` axes of the fitted model) shares one fit per held-out block
# among candidates that differ only in ``n_components``; any other is refitted per candidate.

#: Default temporal windows (those longer than a quarter of a held-out block are dropped).
WINDOWS: tuple[int, ...] = (1, 3, 5, 7, 9)

#: Sigma factors (of the median distance between the samples) and ``n_components`` values the
#: other pre-images are searched over (the seed's fixed point gets the full grid).
SUB_SIGMA_FACTORS: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0, 8.0)
SUB_K_LADDER: tuple[int, ...] = (2, 4, 8, 16, 32, 64, 128, 256, 512)

#: The learned pre-image's width, as multiples of the median feature-space distance between
#: training samples for the candidate's sigma, and its ridge parameters.
PREIMAGE_SIGMA_FACTORS: tuple[float, ...] = (1.0, 2.0)
PREIMAGE_ALPHAS: tuple[float, ...] = (1e-4, 1e-2)

#: The learned pre-image is learned once per (k, width, ridge) and split (an M x M solve), so
#: it gets the smallest grid: these sigma factors and ``n_components`` values.
LEARNED_SIGMA_FACTORS: tuple[float, ...] = (1.0, 2.0, 4.0)
LEARNED_K_LADDER: tuple[int, ...] = (16, 64, 256)

#: Neighbours of the Kwok–Tsang pre-image searched: the paper's 10 confine the pre-image to a
#: 9-dimensional neighbourhood, too few for motion unlike the training frames (CMU boxing:
#: MSE 6.2 with 10, 0.89 with 80, the noisy input 1.48); more neighbours need cleaner
#: distances, so the best count falls with the noise.
KT_NEIGHBORS: tuple[int, ...] = (10, 20, 40, 80)

#: The regularised fixed point's lambda searched besides the seed's lambda = 0.
PREIMAGE_LAMBDAS: tuple[float, ...] = (0.0, 0.05)

# Parameters that only change how a fitted model maps back to poses: candidates that differ
# only in them (and in n_components) share one fit per held-out block.
_PREIMAGE_ONLY = frozenset(
    "preimage preimage_lambda n_neighbors preimage_sigma preimage_alpha init max_iter".split()
)

Progress = Callable[[int, int], None]


# ------------------------------------------------------------------------------- grids
def _expand_grid(param_grid: Any, valid: Sequence[str]) -> list[dict[str, Any]]:
    """scikit-learn's ParameterGrid: a dict (or list of dicts) of value lists -> candidates,
    keys sorted, the last key varying fastest."""
    grids = [param_grid] if isinstance(param_grid, Mapping) else param_grid
    if isinstance(grids, (str, bytes)) or not isinstance(grids, Sequence) or not grids:
        raise InputError(
            f"param_grid must be a dict or a non-empty list of dicts, got {param_grid!r}"
        )
    out: list[dict[str, Any]] = []
    for g in grids:
        if not isinstance(g, Mapping):
            raise InputError(f"param_grid entries must be dicts, got {g!r}")
        for key, values in g.items():
            if key not in valid:
                raise InputError(
                    f"param_grid names {key!r}, not a parameter of the estimator; "
                    f"valid: {sorted(valid)}"
                )
            if isinstance(values, (str, bytes)) or not isinstance(values, (Sequence, np.ndarray)):
                raise InputError(f"param_grid[{key!r}] must be a list of values, got {values!r}")
            if len(values) == 0:
                raise InputError(f"param_grid[{key!r}] is empty")
        keys = sorted(g)
        for combo in itertools.product(*(list(g[k]) for k in keys)):
            out.append({k: _plain(v) for k, v in zip(keys, combo, strict=True)})
    return out


def _plain(v: Any) -> Any:
    """NumPy scalars to Python scalars (so parameters print and compare plainly)."""
    if isinstance(v, np.generic):
        return v.item()
    return v


def _fold_capacity(
    est: BaseDenoiser, n_train: int, n_features: int, lengths: Sequence[int] | None = None
) -> int:
    """The largest ``n_components`` a model fitted on ``n_train`` poses (in contiguous runs
    of ``lengths`` frames; None: one run) can have (predicted)."""
    w = int(est.get_params().get("window", 1) or 1)
    if w > 1:
        runs = [n_train] if lengths is None else list(lengths)
        n_train = max(1, sum(max(0, r - w + 1) for r in runs))
        n_features *= w
    if isinstance(est, PCADenoiser):
        return min(n_train, n_features)
    if isinstance(est, GreedyKernelPCADenoiser):
        if est.n_basis is not None:
            return min(int(est.n_basis), n_train)
        if est.fraction is not None:
            return max(1, min(n_train, int(np.floor(float(est.fraction) * n_train + 0.5))))
        return n_train
    return n_train


def _windows_for(estimator: BaseDenoiser, n: int, n_splits: int) -> list[int]:
    """The default windows usable on a motion of ``n`` frames cut into ``n_splits`` blocks."""
    if "window" not in estimator.get_params():
        return [1]
    block = n // n_splits
    return [w for w in WINDOWS if w == 1 or 4 * w <= block]


def _feature_median(sigma: float, med: float) -> float:
    """The median feature-space distance between samples whose median pose distance is
    ``med`` under a Gaussian kernel of width ``sigma`` (the scale of the learned pre-image's
    input, the training samples' coordinates)."""
    return float(np.sqrt(max(2.0 - 2.0 * np.exp(-(med**2) / (2.0 * sigma**2)), 1e-12)))


def default_param_grid(
    estimator: BaseDenoiser, X: ArrayLike, n_splits: int = 3, *, extended: bool = True
) -> Any:
    """The grid :func:`tune` searches when ``param_grid`` is None.

    The seed's grid (``extended=False``, a dict): PCA: ``n_components`` over :data:`K_LADDER`
    up to ``min(n_train, n_values)``. Gaussian KPCA and GKPCA: ``sigma`` over
    :data:`SIGMA_FACTORS` (0.25 to 8) times the median pairwise distance of ``X``, and
    ``n_components`` over :data:`K_LADDER` up to the number of poses (GKPCA: basis frames) a
    model fitted on one tuning split can hold. ``n_train`` is the size of the smallest
    training split (``X`` without one held-out block).

    The default (``extended=True``, a list of dicts, one per window and pre-image) also
    searches the temporal ``window`` over :data:`WINDOWS` (those up to a quarter of a held-out
    block; sigma then scales with the median distance between windows) and, for the Gaussian
    kernel, the pre-image: the seed's per-frame fixed point on the full grid above; on a
    smaller grid (sigma factors :data:`SUB_SIGMA_FACTORS`, k in :data:`SUB_K_LADDER`) the
    windowed fixed point, the regularised one (per frame, ``preimage_lambda`` in
    :data:`PREIMAGE_LAMBDAS`) and ``"kwok-tsang"`` (``n_neighbors`` over
    :data:`KT_NEIGHBORS`); and ``"learned"`` (sigma factors
    :data:`LEARNED_SIGMA_FACTORS`, k in :data:`LEARNED_K_LADDER`) with ``preimage_sigma``
    over :data:`PREIMAGE_SIGMA_FACTORS` times the median feature-space distance between
    samples and ``preimage_alpha`` over :data:`PREIMAGE_ALPHAS`.
    Estimators without ``window``/``preimage`` parameters get the seed's grid.

    Parameters
    ----------
    estimator : PCADenoiser, KernelPCADenoiser or GreedyKernelPCADenoiser
    X : array_like of shape (n_frames, n_values)
        The training motion.
    n_splits : int, default=3
    extended : bool, default=True
        Also search windows and pre-images.

    Returns
    -------
    dict of lists, or list of dicts

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca import KernelPCADenoiser
    >>> X = np.random.default_rng(0).normal(size=(60, 4))
    >>> g = default_param_grid(KernelPCADenoiser(), X, extended=False)
    >>> len(g["sigma"]), max(g["n_components"])
    (10, 32)
    >>> sorted({d["preimage"][0] for d in default_param_grid(KernelPCADenoiser(), X)})
    ['fixed-point', 'kwok-tsang', 'learned']
    """
    A = check_array(X)
    n_splits = check_int(n_splits, "n_splits", 2, max(2, A.shape[0] // 2))
    n_train = A.shape[0] - int(np.ceil(A.shape[0] / n_splits))
    params = estimator.get_params()
    if not extended or not isinstance(estimator, (PCADenoiser, KernelPCADenoiser)):
        return _seed_grid(estimator, A, n_train)
    windows = _windows_for(estimator, A.shape[0], n_splits)
    kernel_pre = (
        isinstance(estimator, KernelPCADenoiser)
        and "preimage" in params
        and estimator.kernel in ("gaussian", "rbf")
    )
    if windows == [1] and not kernel_pre:
        return _seed_grid(estimator, A, n_train)
    grids: list[dict[str, list[Any]]] = []
    for w in windows:
        est_w = _clone(estimator, window=w) if "window" in params else estimator
        # a split's training frames are two runs around the block (one for the end blocks)
        cap = _fold_capacity(est_w, n_train, A.shape[1], [n_train // 2, n_train - n_train // 2])
        ks = [k for k in K_LADDER if k <= cap]
        if isinstance(estimator, PCADenoiser) and cap not in ks:
            ks.append(cap)
        sub_ks = [k for k in SUB_K_LADDER if k <= cap] or ks[-1:]
        win = {"window": [w]} if "window" in params else {}
        if not isinstance(estimator, KernelPCADenoiser):
            grids.append({**win, "n_components": ks})
            continue
        if estimator.kernel not in ("gaussian", "rbf"):
            grids.append({**win, "n_components": ks})
            continue
        med = median_distance(stack_windows(A, w))
        full = [f * med for f in SIGMA_FACTORS]
        sub = [f * med for f in SUB_SIGMA_FACTORS]
        if not kernel_pre:
            grids.append({**win, "sigma": full, "n_components": ks})
            continue
        grids.append(
            {
                **win,
                "preimage": ["fixed-point"],
                "preimage_lambda": [0.0],
                "sigma": full if w == 1 else sub,
                "n_components": ks if w == 1 else sub_ks,
            }
        )
        lams = [lam for lam in PREIMAGE_LAMBDAS if lam != 0.0]
        if lams and w == 1:
            grids.append(
                {
                    **win,
                    "preimage": ["fixed-point"],
                    "preimage_lambda": lams,
                    "sigma": sub,
                    "n_components": sub_ks,
                }
            )
        grids.append(
            {
                **win,
                "preimage": ["kwok-tsang"],
                "n_neighbors": list(KT_NEIGHBORS),
                "sigma": sub,
                "n_components": sub_ks,
            }
        )
        learned_ks = [k for k in LEARNED_K_LADDER if k <= cap] or ks[-1:]
        for sg in (f * med for f in LEARNED_SIGMA_FACTORS):
            fm = _feature_median(sg, med)
            grids.append(
                {
                    **win,
                    "preimage": ["learned"],
                    "sigma": [sg],
                    "preimage_sigma": [f * fm for f in PREIMAGE_SIGMA_FACTORS],
                    "preimage_alpha": list(PREIMAGE_ALPHAS),
                    "n_components": learned_ks,
                }
            )
    return grids


def _seed_grid(estimator: BaseDenoiser, A: NDArray[np.float64], n_train: int) -> dict[str, Any]:
    cap = _fold_capacity(estimator, n_train, A.shape[1])
    ks = [k for k in K_LADDER if k <= cap]
    if isinstance(estimator, PCADenoiser):
        if cap not in ks:
            ks.append(cap)
        return {"n_components": ks}
    if isinstance(estimator, KernelPCADenoiser):  # GKPCA is a subclass
        kernel = estimator.kernel
        if kernel in ("gaussian", "rbf"):
            med = median_distance(A)
            return {"sigma": [f * med for f in SIGMA_FACTORS], "n_components": ks}
        return {"n_components": ks}
    raise InputError(
        f"no default param_grid for {type(estimator).__name__}; pass param_grid explicitly"
    )


# ------------------------------------------------------------------------------- folds
# ------------------------------------------------------------------------------- models
def _prefix_denoiser(est: BaseDenoiser) -> Callable[[Any, NDArray[np.float64], int], Any] | None:
    """A function ``(fitted, X, k) -> de-noised X`` using the first k axes of ``fitted``
    (the estimator's ``_denoise_prefix``), or None when this estimator has no fast path."""
    if getattr(type(est), "_denoise_prefix", None) is None:
        return None
    return lambda m, A, k: m._denoise_prefix(A, k)


def _same_value(a: Any, b: Any) -> bool:
    try:
        return bool(np.all(a == b)) and type(a) is type(b)
    except Exception:
        return a is b


def _groups(candidates: list[dict[str, Any]]) -> list[tuple[dict[str, Any], list[int]]]:
    """Candidates grouped by everything but ``n_components``."""
    groups: list[tuple[dict[str, Any], list[int]]] = []
    for i, c in enumerate(candidates):
        rest = {k: v for k, v in c.items() if k != "n_components"}
        for g, members in groups:
            if g.keys() == rest.keys() and all(_same_value(g[k], rest[k]) for k in g):
                members.append(i)
                break
        else:
            groups.append((rest, [i]))
    return groups


# ------------------------------------------------------------------------------- search
def _check_common(
    estimator: Any, X: ArrayLike, n_splits: Any, gap: Any, max_eval_frames: Any
) -> tuple[NDArray[np.float64], int, int, int | None]:
    if not isinstance(estimator, BaseDenoiser):
        raise InputError(
            f"estimator must be a gkpca de-noiser (PCADenoiser, KernelPCADenoiser, "
            f"GreedyKernelPCADenoiser, ...), got {type(estimator).__name__}"
        )
    A = check_array(X)
    n = A.shape[0]
    gap = check_int(gap, "gap", 0)
    if n < 4:
        raise InputError(f"X has {n} frames; tuning needs at least 4 (shape {A.shape})")
    n_splits = check_int(n_splits, "n_splits", 2, n // 2)
    if n - int(np.ceil(n / n_splits)) - 2 * gap < 2:
        raise InputError(
            f"gap={gap} leaves fewer than 2 training frames per split for X of {n} frames "
            f"and n_splits={n_splits}"
        )
    mef = None if max_eval_frames is None else check_int(max_eval_frames, "max_eval_frames", 1)
    return A, n_splits, gap, mef


def _noise_levels(noise_std: Any) -> list[float]:
    levels = [noise_std] if isinstance(noise_std, numbers.Real) else list(noise_std)
    if not levels:
        raise InputError("noise_stds is empty")
    return [check_float(s, "noise_std") for s in levels]


def _fit_seg(estimator: BaseDenoiser, params: dict[str, Any], A: NDArray[np.float64]) -> Any:
    """``estimator`` with ``params`` fitted on ``A`` (on its runs, when it carries them)."""
    return _clone(estimator, **params).fit(A)


def _level_scores(
    fn: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    clean: NDArray[np.float64],
    levels: list[float],
    z: NDArray[np.float64],
    windowed: bool,
) -> list[float]:
    """MSE at every noise level (see ``_denoised_levels``)."""
    return [_mse(clean, Z) for Z in _denoised_levels(fn, clean, levels, z, windowed)]


def _split_params(
    estimator: BaseDenoiser, c: dict[str, Any]
) -> tuple[dict[str, Any], dict[str, Any]]:
    """A candidate's parameters that change the fit, and its pre-image-only parameters (the
    fixed-point tolerance is ``tol`` for KPCA, ``preimage_tol`` for GKPCA)."""
    pre_only = set(_PREIMAGE_ONLY)
    pre_only.add("preimage_tol" if isinstance(estimator, GreedyKernelPCADenoiser) else "tol")
    if not isinstance(estimator, KernelPCADenoiser):
        pre_only = set()
    fit = {k: v for k, v in c.items() if k not in pre_only}
    pre = {k: v for k, v in c.items() if k in pre_only}
    return fit, pre


def _search(
    estimator: BaseDenoiser,
    A: NDArray[np.float64],
    levels: list[float],
    candidates: list[dict[str, Any]],
    n_splits: int,
    rng: np.random.Generator,
    gap: int,
    max_eval_frames: int | None,
    progress: Progress | None,
) -> NDArray[np.float64]:
    """MSE of every (noise level, candidate, split): array (L, C, S)."""
    folds = _blocks(A.shape[0], n_splits, gap)
    base = estimator.get_params()
    wins = [int(c.get("window", base.get("window", 1)) or 1) for c in candidates]
    wmax = max(wins)
    contiguous = wmax > 1
    mef = max_eval_frames
    if contiguous and mef is not None:
        mef = max(mef, wmax)
    evals = [_eval_rows(block, mef, contiguous) for _, block in folds]
    unit = _unit_noise(rng, evals, A.shape[1])
    mse = np.full((len(levels), len(candidates), n_splits), np.nan)
    fast = _prefix_denoiser(estimator)
    pre_names = sorted({k for c in candidates for k in _split_params(estimator, c)[1]})
    pre_base = {k: base[k] for k in pre_names}
    if fast is None:
        groups = [(c, [i]) for i, c in enumerate(candidates)]
    else:
        # candidates differing only in n_components and pre-image parameters share a fit
        groups = _groups([_split_params(estimator, c)[0] for c in candidates])
    default_k = base.get("n_components")
    total, done = len(groups) * n_splits, 0
    for (train, _), rows, z, s in zip(folds, evals, unit, range(n_splits), strict=True):
        A_train, clean = A[train], A[rows]
        lengths = _runs(train)
        for rest, members in groups:
            probe = _clone(estimator, **rest)
            cap = _fold_capacity(probe, train.size, A.shape[1], lengths)
            windowed = int(probe.get_params().get("window", 1) or 1) > 1
            seg = estimator
            if windowed and len(lengths) > 1:
                seg = _clone(estimator)
                seg._fit_segments = list(lengths)
            if fast is None:
                (i,) = members
                params = dict(candidates[i])
                k = params.get("n_components", default_k)
                if k is not None and "n_components" in base:
                    params["n_components"] = _resolve_k(k, cap)
                model = _fit_seg(seg, params, A_train)
                mse[:, i, s] = _level_scores(model.denoise, clean, levels, z, windowed)
            else:
                ks = [
                    _resolve_k(candidates[i].get("n_components", default_k), cap) for i in members
                ]
                model = _fit_fold(seg, rest, A_train, max(ks))
                have = int(model.n_components_)
                cache: dict[Any, list[float]] = {}
                for i, k in zip(members, ks, strict=True):
                    ke = min(k, have)
                    pre = {**pre_base, **_split_params(estimator, candidates[i])[1]}
                    key = (ke, tuple(sorted((n, repr(v)) for n, v in pre.items())))
                    if key not in cache:
                        if pre:
                            model.set_params(**pre)
                        cache[key] = _level_scores(
                            lambda B, m=model, ke=ke: fast(m, B, ke), clean, levels, z, windowed
                        )
                    mse[:, i, s] = cache[key]
            done += 1
            if progress is not None:
                progress(done, total)
    return mse


def _results(
    candidates: list[dict[str, Any]], mse: NDArray[np.float64]
) -> tuple[dict[str, Any], int]:
    """scikit-learn style ``cv_results_`` (scores are -MSE) and the best candidate's index."""
    scores = -mse  # (C, S)
    names = sorted({k for c in candidates for k in c})
    res: dict[str, Any] = {"params": [dict(c) for c in candidates]}
    for name in names:
        col = np.ma.MaskedArray(np.empty(len(candidates), dtype=object), mask=True)
        for i, c in enumerate(candidates):
            if name in c:
                col[i] = c[name]
        res[f"param_{name}"] = col
    for s in range(scores.shape[1]):
        res[f"split{s}_test_score"] = scores[:, s].copy()
    mean = scores.mean(axis=1)
    res["mean_test_score"] = mean
    res["std_test_score"] = scores.std(axis=1)
    order = np.argsort(-mean, kind="stable")
    rank = np.empty(len(candidates), dtype=np.int32)
    rank[order] = np.arange(1, len(candidates) + 1)
    for i in range(1, len(order)):  # ties share the lower rank, as in scikit-learn
        if mean[order[i]] == mean[order[i - 1]]:
            rank[order[i]] = rank[order[i - 1]]
    res["rank_test_score"] = rank
    # Scores equal to round-off (e.g. every k above the data's rank) are a tie: the first such
    # candidate in grid order (the smaller window and k) wins, not whichever rounded higher.
    top = mean[order[0]]
    tied = np.flatnonzero(mean >= top - 1e-9 * max(abs(top), np.finfo(float).tiny))
    rank[tied] = 1
    return res, int(tied[0])


def _refit(
    estimator: BaseDenoiser,
    A: NDArray[np.float64],
    params: dict[str, Any],
    res: dict[str, Any],
    best: int,
    noise_std: float,
    n_splits: int,
) -> BaseDenoiser:
    k = params.get("n_components", estimator.get_params().get("n_components"))
    if k is None:
        model = _clone(estimator, **params).fit(A)
    else:
        cap = _fold_capacity(_clone(estimator, **params), A.shape[0], A.shape[1])
        rest = {p: v for p, v in params.items() if p != "n_components"}
        model = _fit_fold(estimator, rest, A, _resolve_k(k, cap))
    model.best_params_ = dict(res["params"][best])
    model.best_index_ = best
    model.best_score_ = float(res["mean_test_score"][best])
    model.cv_results_ = res
    model.n_splits_ = n_splits
    model.noise_std_ = noise_std
    return model


def tune_levels(
    estimator: BaseDenoiser,
    X: ArrayLike,
    noise_stds: Sequence[float],
    param_grid: Any = None,
    n_splits: int = 3,
    random_state: Any = None,
    *,
    gap: int = 0,
    max_eval_frames: int | None = None,
    refit: bool = True,
    progress: Progress | None = None,
) -> list[Any]:
    """:func:`tune` for several noise levels at once, sharing every fit between them.

    Parameters
    ----------
    estimator, X, param_grid, n_splits, random_state, gap, max_eval_frames :
        As in :func:`tune`.
    noise_stds : sequence of float
        Noise standard deviations (``>= 0``), one search each. The held-out blocks see the
        same standard normal draw, scaled per level.
    refit : bool, default=True
        Refit the best setting of each level on all of ``X``. With ``False`` the entries are
        the bare ``(best_params, cv_results)`` pairs.
    progress : callable or None
        Called as ``progress(done, total)`` after each shared fit.

    Returns
    -------
    list
        One fitted estimator per level (with ``best_params_``, ``best_score_``,
        ``cv_results_``), or ``(best_params, cv_results)`` pairs when ``refit=False``.

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca import PCADenoiser
    >>> X = np.random.default_rng(0).normal(size=(200, 2)) @ np.ones((2, 6))
    >>> grid = {"n_components": [1, 2, 3]}
    >>> [m.best_params_["n_components"] for m in tune_levels(PCADenoiser(), X, [0.1, 0.2],
    ...                                                         grid, random_state=0)]
    [1, 1]
    """
    A, n_splits, gap, mef = _check_common(estimator, X, n_splits, gap, max_eval_frames)
    levels = _noise_levels(noise_stds)
    grid = default_param_grid(estimator, A, n_splits) if param_grid is None else param_grid
    candidates = _expand_grid(grid, list(estimator.get_params()))
    rng = np.random.default_rng(random_state)
    mse = _search(estimator, A, levels, candidates, n_splits, rng, gap, mef, progress)
    out: list[Any] = []
    for li, std in enumerate(levels):
        res, best = _results(candidates, mse[li])
        res["noise_std"] = std
        if refit:
            out.append(_refit(estimator, A, candidates[best], res, best, std, n_splits))
        else:
            out.append((dict(candidates[best]), res))
    return out


def tune(
    estimator: BaseDenoiser,
    X: ArrayLike,
    noise_std: float,
    param_grid: Any = None,
    n_splits: int = 3,
    random_state: Any = None,
    *,
    gap: int = 0,
    max_eval_frames: int | None = None,
) -> BaseDenoiser:
    """Tune a de-noiser on its training motion only; return the best setting refitted on ``X``.

    The motion ``X`` is cut into ``n_splits`` contiguous blocks of frames. For each block, a
    copy of ``estimator`` with the candidate parameters is fitted on the other frames, the
    block gets Gaussian noise of standard deviation ``noise_std``, and is de-noised; the
    candidate's score is minus the mean squared pose error ``1/N sum_i |x_i - x^_i|^2``
    averaged over blocks. The best candidate is refitted on all of ``X``.

    Parameters
    ----------
    estimator : PCADenoiser, KernelPCADenoiser, GreedyKernelPCADenoiser or another gkpca
        de-noiser
        Parameters the grid does not name keep the values set on it. It is not modified.
    X : array_like of shape (n_frames, n_values)
        The clean training motion, frames in time order.
    noise_std : float
        Standard deviation of the synthetic pose-space noise (``>= 0``).
    param_grid : dict, list of dicts or None
        scikit-learn's form: parameter names to lists of values; a list of dicts searches
        each grid. ``None``: :func:`default_param_grid` (sigma 0.25-8 × the median pairwise
        distance and k up to several hundred, bounded by the training size).
    n_splits : int, default=3
        Number of held-out blocks (``2 <= n_splits <= n_frames // 2``).
    random_state : int, numpy Generator or None
        Seed of the synthetic noise.
    gap : int, default=0
        Frames left out of the training set on each side of a held-out block (neighbouring
        frames of a motion are nearly equal; a gap makes the held-out block more like a new
        trial).
    max_eval_frames : int or None
        De-noise at most this many evenly spaced frames of each block (faster on long
        motions); a centred contiguous run of them for an estimator with ``window > 1``.

    Returns
    -------
    estimator
        A new estimator of the same class with the best parameters, fitted on ``X``, with

        - ``best_params_`` : dict, the best candidate,
        - ``best_score_`` : float, its mean score (-MSE),
        - ``best_index_`` : int, its index in ``cv_results_["params"]``,
        - ``cv_results_`` : dict of arrays as in scikit-learn (``params``, ``param_<name>``,
          ``split<i>_test_score``, ``mean_test_score``, ``std_test_score``,
          ``rank_test_score``),
        - ``noise_std_``, ``n_splits_``.

    Notes
    -----
    ``n_components`` values above what a split's model can hold (its training frames; for
    GKPCA its basis frames) are clipped to it for that split. Candidates differing only in
    ``n_components`` share one fit per split: the largest k is fitted and the smaller ones use
    its leading axes (the same eigendecomposition and, for GKPCA, the same selection).

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca import KernelPCADenoiser
    >>> t = np.linspace(0, 8 * np.pi, 400)
    >>> X = np.c_[np.cos(t), np.sin(t), 0.5 * np.cos(2 * t)]
    >>> best = tune(KernelPCADenoiser(), X, noise_std=0.1,
    ...             param_grid={"sigma": [0.3, 1.0], "n_components": [2, 8]}, random_state=0)
    >>> sorted(best.best_params_), best.best_score_ < 0
    (['n_components', 'sigma'], True)
    >>> best.cv_results_["mean_test_score"].shape
    (4,)
    """
    return tune_levels(
        estimator,
        X,
        _noise_levels(noise_std),
        param_grid,
        n_splits,
        random_state,
        gap=gap,
        max_eval_frames=max_eval_frames,
    )[0]
