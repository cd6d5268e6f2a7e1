"""The method comparison: the pre-images (fixed point, learned, Kwok–Tsang), temporal
windows and scikit-learn's KernelPCA, each tuned on the training trial, at
``Config.compare_levels`` (rows with ``experiment="methods"``)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._base import BaseDenoiser, check_array, mean_squared_error, median_distance
from .._estimators import KernelPCADenoiser, PCADenoiser
from .._greedy import GreedyKernelPCADenoiser
from .._windows import stack_windows
from ..tuning import _feature_median, _fit_fold, _fold_capacity, _resolve_k, tune_levels
from .protocol import Config, Trial, _derive, _Log, _stride


# ------------------------------------------------------------------------------- method comparison
class _SklearnKPCA(BaseDenoiser):
    """scikit-learn's KernelPCA (rbf, ``fit_inverse_transform=True``) as a de-noiser, so that
    :func:`gkpca.tune` tunes it with exactly gkpca's protocol (folds, noise draws)."""

    def __init__(self, n_components: int | None = None, gamma: float = 1.0, alpha: float = 1.0):
        self.n_components = n_components
        self.gamma = gamma
        self.alpha = alpha

    def fit(self, X: Any, y: object = None) -> _SklearnKPCA:
        from sklearn.decomposition import KernelPCA

        A = check_array(X)
        k = min(int(self.n_components or 8), A.shape[0])
        self.model_ = KernelPCA(
            n_components=k,
            kernel="rbf",
            gamma=float(self.gamma),
            alpha=float(self.alpha),
            fit_inverse_transform=True,
            eigen_solver="dense",
        ).fit(A)
        self.n_components_ = k
        self.n_features_in_ = A.shape[1]
        return self

    def denoise(self, X: Any) -> NDArray[np.float64]:
        A = check_array(X)
        return np.asarray(self.model_.inverse_transform(self.model_.transform(A)))


def _comparison_grids(X: NDArray[np.float64], config: Config) -> dict[str, tuple[Any, list[Any]]]:
    """The estimators and grids (lists of dicts, one per window and pre-image) of the table."""
    ks = list(config.compare_k_values)
    out: dict[str, tuple[Any, list[Any]]] = {}
    out["PCA"] = (
        PCADenoiser(),
        [{"window": [w], "n_components": ks} for w in config.compare_windows],
    )
    for name, est in (
        ("KPCA", KernelPCADenoiser()),
        ("GKPCA", GreedyKernelPCADenoiser(fraction=config.gkpca_fraction, random_state=0)),
    ):
        grids: list[Any] = []
        for w in config.compare_windows:
            med = median_distance(stack_windows(X, w))
            sig = [f * med for f in config.compare_sigma_factors]
            # windows are far apart relative to frames: their fixed point gets wider kernels
            wsig = sig if w == 1 else [f * med for f in config.compare_window_sigma_factors]
            grids.append(
                {"window": [w], "preimage": ["fixed-point"], "sigma": wsig, "n_components": ks}
            )
            if name == "KPCA" and w == 1:
                grids.append(
                    {
                        "window": [w],
                        "preimage": ["kwok-tsang"],
                        "n_neighbors": list(config.compare_kt_neighbors),
                        "sigma": sig,
                        "n_components": ks,
                    }
                )
            for sg in sig:
                fm = _feature_median(sg, med)
                grids.append(
                    {
                        "window": [w],
                        "preimage": ["learned"],
                        "sigma": [sg],
                        "preimage_sigma": [fm, 2.0 * fm],
                        "preimage_alpha": list(config.compare_alphas),
                        "n_components": ks,
                    }
                )
        out[name] = (est, grids)
    return out


def _comparison_variants(name: str) -> list[tuple[str, Callable[[dict[str, Any]], bool]]]:
    """Rows of the table drawn from one search: (label, which candidates)."""
    w1 = lambda p: p.get("window", 1) == 1  # noqa: E731
    if name == "PCA":
        return [("PCA", w1), ("PCA windowed", lambda p: not w1(p))]
    out = [
        (f"{name} {pre}", lambda p, pre=pre: w1(p) and p.get("preimage") == pre)
        for pre in (
            ("fixed-point", "learned", "kwok-tsang")
            if name == "KPCA"
            else ("fixed-point", "learned")
        )
    ]
    return out + [(f"{name} windowed", lambda p: not w1(p))]


def _comparison(
    trial: Trial, config: Config, log: _Log, mi: int
) -> tuple[list[dict[str, Any]], str]:
    """Pre-images, windows and scikit-learn's tuned KernelPCA at ``config.compare_levels``;
    every method tuned on the (subsampled) training trial only, the same folds and noise."""
    s = _stride(trial.train.shape[0], config.compare_max_frames)
    X = np.ascontiguousarray(trial.train[::s])
    T = np.ascontiguousarray(trial.test[::s][: config.compare_max_frames])
    sd = float(X.std(axis=0).mean())
    stds = [lv * sd for lv in config.compare_levels]
    seed = _derive(config.seed, mi, 8)
    kw = dict(gap=config.gap, max_eval_frames=None, refit=False)
    searches = _comparison_grids(X, config)
    note = ""
    try:
        import sklearn  # noqa: F401

        meds = median_distance(X)
        gammas = [1.0 / (2.0 * (f * meds) ** 2) for f in config.compare_sigma_factors]
        searches["scikit-learn KernelPCA"] = (
            _SklearnKPCA(),
            [
                {
                    "gamma": gammas,
                    "alpha": list(config.compare_sklearn_alphas),
                    "n_components": list(config.compare_k_values),
                }
            ],
        )
    except ImportError:
        note = "scikit-learn is not installed: its KernelPCA rows are skipped."
    found: dict[str, list[tuple[dict[str, Any], dict[str, Any]]]] = {}
    fit_s: dict[str, float] = {}
    for name, (est, grid) in searches.items():
        t0 = time.perf_counter()
        found[name] = tune_levels(
            est,
            X,
            stds,
            grid,
            config.n_splits,
            seed,
            progress=log.bar(f"{trial.motion} {name}"),
            **kw,
        )
        fit_s[name] = time.perf_counter() - t0
        log(f"{trial.motion}: method comparison: {name} tuned in {fit_s[name]:.1f} s")
    rows: list[dict[str, Any]] = []
    for li, (level, std) in enumerate(zip(config.compare_levels, stds, strict=True)):
        rs = _derive(config.seed, mi, 9, li)
        noisy = T + np.random.default_rng(rs).normal(0.0, std, T.shape)
        base = {
            "experiment": "methods",
            "motion": trial.motion,
            "protocol": "different-trial",
            "x_name": "noise_level",
            "x": level,
            "noise_level": level,
            "noise_std": std,
            "n_train": X.shape[0],
            "n_test": T.shape[0],
            "n_values": X.shape[1],
            "seed": rs,
        }
        rows.append({**base, "method": "noisy", "mse": mean_squared_error(T, noisy)})
        picks: list[tuple[float, str, dict[str, Any]]] = []
        for name, per_level in found.items():
            est = searches[name][0]
            _, res = per_level[li]
            params, scores = res["params"], np.asarray(res["mean_test_score"])
            variants = (
                [("scikit-learn KernelPCA", lambda p: True)]
                if name.startswith("scikit")
                else _comparison_variants(name)
            )
            for label, which in variants:
                idx = [i for i, p in enumerate(params) if which(p)]
                if not idx:
                    continue
                i = max(idx, key=lambda j: scores[j])
                if not name.startswith("scikit"):
                    picks.append((float(scores[i]), name, params[i]))
                rows.append(
                    {
                        **base,
                        **_comparison_row(est, params[i], X, T, noisy),
                        "method": label,
                        "cv_mse": -float(scores[i]),
                    }
                )
        # the tuner's pick: the best cross-validated candidate of every gkpca search
        score, name, p = max(picks, key=lambda t: t[0])
        row = _comparison_row(searches[name][0], p, X, T, noisy)
        rows.append(
            {
                **base,
                **row,
                "method": "gkpca tuned",
                "cv_mse": -score,
                "picked": f"{name} {_params_text(p)}",
            }
        )
    return rows, note


def _params_text(p: dict[str, Any]) -> str:
    return ", ".join(
        f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in sorted(p.items())
    )


def _comparison_row(
    est: Any,
    params: dict[str, Any],
    X: NDArray[np.float64],
    T: NDArray[np.float64],
    noisy: NDArray[np.float64],
) -> dict[str, Any]:
    """Refit one candidate on the whole training trial and de-noise the test trial."""
    from ..tuning import _clone

    t0 = time.perf_counter()
    rest = {k: v for k, v in params.items() if k != "n_components"}
    probe = _clone(est, **rest)
    k = _resolve_k(params.get("n_components"), _fold_capacity(probe, X.shape[0], X.shape[1]))
    if isinstance(est, _SklearnKPCA):
        model = probe.set_params(n_components=k).fit(X)
    else:
        model = _fit_fold(est, rest, X, k)
    fit = time.perf_counter() - t0
    t0 = time.perf_counter()
    Z = model.denoise(noisy)
    sec = time.perf_counter() - t0
    out = {
        "mse": mean_squared_error(T, Z),
        "seconds": sec,
        "fit_seconds": fit,
        "n_components": int(getattr(model, "n_components_", k)),
        "params": _params_text(params),
    }
    if "sigma" in params:
        out["sigma"] = params["sigma"]
    if isinstance(model, GreedyKernelPCADenoiser):
        out["n_basis"] = int(len(model.basis_indices_))
    return out
