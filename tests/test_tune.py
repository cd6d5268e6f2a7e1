"""gkpca.tune: picks from the grid, finds known answers, sees only training data, refits."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import gkpca
from gkpca import GreedyKernelPCADenoiser, InputError, KernelPCADenoiser, PCADenoiser
from gkpca.tuning import K_LADDER, SIGMA_FACTORS, default_param_grid, tune, tune_levels


def low_rank(n: int, rank: int, d: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 6 * np.pi, n)
    # smooth latent curves (a "motion"), well above the noise in every latent direction
    latent = np.stack([np.sin((j + 1) * t + j) * 3.0 for j in range(rank)], axis=1)
    return latent @ np.linalg.qr(rng.normal(size=(d, rank)))[0].T


# --------------------------------------------------------------------------- known answers
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pca_finds_the_true_rank(seed):
    X = low_rank(240, 3, 12, seed)
    grid = default_param_grid(PCADenoiser(), X, extended=False)  # per frame: the rank
    best = tune(PCADenoiser(), X, noise_std=0.3, param_grid=grid, random_state=seed)
    assert best.best_params_ == {"n_components": 3}
    assert best.n_components_ == 3


def test_linear_kernel_finds_the_true_rank():
    X = low_rank(150, 4, 10, 5)
    best = tune(
        KernelPCADenoiser(kernel="linear"),
        X,
        0.3,
        param_grid={"n_components": [1, 2, 3, 4, 5, 6, 8]},
        random_state=0,
    )
    assert best.best_params_["n_components"] == 4


def test_kernel_grid_winner_is_the_argmax_and_from_the_grid():
    t = np.linspace(0, 8 * np.pi, 300)
    X = np.c_[np.cos(t), np.sin(t), 0.3 * np.cos(3 * t)]
    grid = {"sigma": [0.2, 0.6, 2.0], "n_components": [2, 6, 12]}
    best = tune(KernelPCADenoiser(), X, 0.1, param_grid=grid, random_state=0)
    res = best.cv_results_
    i = int(np.argmax(res["mean_test_score"]))
    assert best.best_index_ == i and res["rank_test_score"][i] == 1
    assert best.best_params_ == res["params"][i]
    assert best.best_params_["sigma"] in grid["sigma"]
    assert best.best_params_["n_components"] in grid["n_components"]
    assert best.best_score_ == pytest.approx(res["mean_test_score"][i])
    split = np.stack([res[f"split{s}_test_score"] for s in range(3)])
    np.testing.assert_allclose(split.mean(0), res["mean_test_score"])
    assert len(res["params"]) == 9 and np.all(res["mean_test_score"] < 0)
    assert list(res["param_sigma"]) == [p["sigma"] for p in res["params"]]


# --------------------------------------------------------------------------- fast path
class SlowKPCA(KernelPCADenoiser):
    """A KPCA with an extra parameter and no prefix hook: tune refits it per candidate."""

    _denoise_prefix = None

    def __init__(self, n_components=None, sigma=None, extra=0, n_jobs=None):
        super().__init__(n_components=n_components, sigma=sigma, n_jobs=n_jobs)
        self.extra = extra


class SlowGKPCA(GreedyKernelPCADenoiser):
    _denoise_prefix = None

    def __init__(self, n_components=None, sigma=None, fraction=0.3, extra=0):
        super().__init__(n_components=n_components, sigma=sigma, fraction=fraction)
        self.extra = extra


class SlowPCA(PCADenoiser):
    _denoise_prefix = None

    def __init__(self, n_components=None, extra=0):
        super().__init__(n_components=n_components)
        self.extra = extra


@pytest.mark.parametrize(
    ("fast", "slow", "grid"),
    [
        (PCADenoiser(), SlowPCA(), {"n_components": [1, 2, 3, 5, 9]}),
        (
            KernelPCADenoiser(),
            SlowKPCA(),
            {"sigma": [1.5, 4.0], "n_components": [1, 3, 8, 30, 200]},
        ),
        (
            GreedyKernelPCADenoiser(),
            SlowGKPCA(),
            {"sigma": [1.5, 4.0], "n_components": [2, 5, 20, 200], "fraction": [0.2, 0.5]},
        ),
    ],
)
def test_shared_fits_equal_one_fit_per_candidate(fast, slow, grid):
    """One eigendecomposition (and selection) for every k gives the scores of separate fits."""
    X = low_rank(120, 3, 9, 3) + 0.05 * np.random.default_rng(0).normal(size=(120, 9))
    a = tune(fast, X, 0.4, param_grid=grid, random_state=7)
    b = tune(slow, X, 0.4, param_grid=grid, random_state=7)
    np.testing.assert_allclose(
        a.cv_results_["mean_test_score"], b.cv_results_["mean_test_score"], rtol=1e-6
    )
    assert a.best_params_ == b.best_params_


def test_several_levels_share_fits_but_equal_single_runs():
    X = low_rank(150, 2, 6, 1)
    grid = {"sigma": [2.0, 5.0], "n_components": [2, 8]}
    both = tune_levels(KernelPCADenoiser(), X, [0.2, 0.8], grid, random_state=3)
    for m, std in zip(both, [0.2, 0.8], strict=True):
        # each level alone draws the same unit noise (same seed), scaled to its std
        one = tune(KernelPCADenoiser(), X, std, grid, random_state=3)
        np.testing.assert_allclose(
            m.cv_results_["mean_test_score"], one.cv_results_["mean_test_score"], rtol=1e-9
        )
        assert m.noise_std_ == std


# --------------------------------------------------------------------------- training data only
class Spy(PCADenoiser):
    """Records every array passed to fit and denoise (no prefix hook: the generic path)."""

    _denoise_prefix = None

    log: list[tuple[str, np.ndarray]] = []

    def __init__(self, n_components=None, tag=0):
        super().__init__(n_components=n_components)
        self.tag = tag

    def fit(self, X, y=None):
        Spy.log.append(("fit", np.array(X)))
        return super().fit(X)

    def denoise(self, X):
        Spy.log.append(("denoise", np.array(X)))
        return super().denoise(X)


def _row_index(X: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Index in X of each row of ``rows`` (they must be exact copies)."""
    out = []
    for r in rows:
        hit = np.flatnonzero(np.all(X == r, axis=1))
        assert hit.size >= 1, "a fitted row is not a training frame"
        out.append(hit[0])
    return np.array(out)


@given(
    n=st.integers(12, 60),
    n_splits=st.integers(2, 4),
    gap=st.integers(0, 2),
    std=st.floats(0.05, 2.0),
    seed=st.integers(0, 2**16),
)
def test_tune_sees_only_training_frames_in_blocks(n, n_splits, gap, std, seed):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, 4)) * 10 + np.arange(n)[:, None]  # distinct rows
    Spy.log = []
    best = tune(
        Spy(), X, std, {"n_components": [1, 3]}, n_splits=n_splits, random_state=seed, gap=gap
    )
    log = Spy.log
    *search, (last_kind, last) = log
    assert last_kind == "fit" and np.array_equal(last, X)  # the refit: all of X, nothing else
    covered = []
    i = 0
    while i < len(search):
        kind, fitted = search[i]
        assert kind == "fit"
        train = _row_index(X, fitted)
        kind, noisy = search[i + 1]
        assert kind == "denoise"
        # the de-noised block: X rows plus noise; find them as the nearest frames
        d2 = ((noisy[:, None, :] - X[None, :, :]) ** 2).sum(-1)
        block = np.argmin(d2, axis=1)
        assert np.array_equal(block, np.arange(block[0], block[0] + block.size))  # contiguous
        lo, hi = block[0], block[-1]
        near = np.arange(max(0, lo - gap), min(n, hi + gap + 1))
        assert not np.isin(train, near).any()  # never fitted on the block (or its gap)
        assert set(train) | set(near) == set(range(n))  # fitted on everything else
        resid = noisy - X[block]
        assert abs(resid.std() - std) < 0.5 * std  # noise of the requested size
        covered.extend(block.tolist())
        i += 2
    assert sorted(set(covered)) == list(range(n))  # every frame held out once
    assert best.best_params_["n_components"] in (1, 3)


def test_result_depends_only_on_training_motion_and_seed():
    X = low_rank(100, 2, 5, 0)
    a = tune(
        KernelPCADenoiser(), X, 0.3, {"sigma": [1.0, 3.0], "n_components": [2, 4]}, random_state=11
    )
    b = tune(
        KernelPCADenoiser(),
        X.copy(),
        0.3,
        {"sigma": [1.0, 3.0], "n_components": [2, 4]},
        random_state=11,
    )
    np.testing.assert_array_equal(
        a.cv_results_["mean_test_score"], b.cv_results_["mean_test_score"]
    )
    c = tune(
        KernelPCADenoiser(), X, 0.3, {"sigma": [1.0, 3.0], "n_components": [2, 4]}, random_state=12
    )
    assert not np.array_equal(a.cv_results_["mean_test_score"], c.cv_results_["mean_test_score"])


# --------------------------------------------------------------------------- refit, grids
def test_refit_on_all_data_and_input_untouched():
    X = low_rank(120, 3, 8, 2)
    est = GreedyKernelPCADenoiser(fraction=0.5, max_iter=300)
    best = tune(est, X, 0.3, {"n_components": [2, 4, 8], "sigma": [3.0, 6.0]}, random_state=0)
    assert not hasattr(est, "n_features_in_") and est.get_params()["n_components"] is None
    assert best is not est and best.fraction == 0.5 and best.max_iter == 300
    ref = GreedyKernelPCADenoiser(fraction=0.5, max_iter=300, **best.best_params_).fit(X)
    Y = X + 0.3 * np.random.default_rng(1).normal(size=X.shape)
    np.testing.assert_allclose(best.denoise(Y), ref.denoise(Y))
    assert len(best.basis_indices_) == 60  # fitted on all 120 frames


def test_list_of_grids_and_gkpca_fraction():
    X = low_rank(90, 2, 6, 4)
    grid = [{"n_components": [2, 4], "fraction": [0.2, 0.6]}, {"n_components": [3]}]
    best = tune(GreedyKernelPCADenoiser(sigma=4.0), X, 0.3, grid, random_state=0)
    params = best.cv_results_["params"]
    assert len(params) == 5 and params[-1] == {"n_components": 3}
    assert best.cv_results_["param_fraction"].mask.tolist() == [False] * 4 + [True]
    assert best.best_params_ in params


def test_k_above_a_split_is_clipped():
    X = low_rank(30, 2, 5, 0)
    best = tune(KernelPCADenoiser(sigma=3.0), X, 0.2, {"n_components": [500]}, random_state=0)
    assert best.n_components_ <= 30
    g = tune(GreedyKernelPCADenoiser(sigma=3.0), X, 0.2, {"n_components": [500]}, random_state=0)
    assert g.n_components_ <= len(g.basis_indices_) == 9


def test_default_grids_are_wide():
    X = np.random.default_rng(0).normal(size=(1500, 6))
    med = gkpca.median_distance(X)
    g = default_param_grid(KernelPCADenoiser(), X, extended=False)
    np.testing.assert_allclose(np.array(g["sigma"]) / med, SIGMA_FACTORS)
    assert min(g["sigma"]) <= 0.25 * med and max(g["sigma"]) >= 4 * med
    assert max(g["n_components"]) == 512 and g["n_components"] == list(K_LADDER)
    gg = default_param_grid(GreedyKernelPCADenoiser(), X, extended=False)
    assert max(gg["n_components"]) <= 300 and max(gg["n_components"]) >= 256  # M = 0.3 * 1000
    seed_pca = default_param_grid(PCADenoiser(), X, extended=False)
    assert seed_pca == {"n_components": [1, 2, 3, 4, 6]}
    small = default_param_grid(KernelPCADenoiser(), X[:40], extended=False)
    assert max(small["n_components"]) <= 26
    # the extended default keeps the seed's per-frame fixed-point grid as its first entry
    ext = default_param_grid(KernelPCADenoiser(), X)
    first = ext[0]
    assert first["window"] == [1] and first["preimage"] == ["fixed-point"]
    np.testing.assert_allclose(np.array(first["sigma"]) / med, SIGMA_FACTORS)
    assert first["n_components"] == list(K_LADDER)


def test_default_grid_is_searched():
    from gkpca.tuning import _expand_grid

    X = low_rank(80, 2, 5, 0)
    best = tune(KernelPCADenoiser(), X, 0.3, random_state=0)
    grid = default_param_grid(KernelPCADenoiser(), X)
    cands = _expand_grid(grid, list(KernelPCADenoiser().get_params()))
    assert best.cv_results_["params"] == cands
    assert best.best_params_ in cands
    med = gkpca.median_distance(X)
    seed = default_param_grid(KernelPCADenoiser(), X, extended=False)
    b = tune(KernelPCADenoiser(), X, 0.3, param_grid=seed, random_state=0)
    assert np.min(np.abs(b.best_params_["sigma"] / med - np.array(SIGMA_FACTORS))) < 1e-12
    assert len(b.cv_results_["params"]) == len(SIGMA_FACTORS) * len(seed["n_components"])


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "word"),
    [
        ({"noise_std": -1.0}, "noise_std"),
        ({"noise_std": float("nan")}, "noise_std"),
        ({"n_splits": 1}, "n_splits"),
        ({"n_splits": 100}, "n_splits"),
        ({"param_grid": {"bogus": [1]}}, "bogus"),
        ({"param_grid": {"n_components": []}}, "n_components"),
        ({"param_grid": {"n_components": 3}}, "n_components"),
        ({"param_grid": []}, "param_grid"),
        ({"gap": -1}, "gap"),
        ({"gap": 30}, "gap"),
        ({"max_eval_frames": 0}, "max_eval_frames"),
    ],
)
def test_bad_arguments_raise_input_error_naming_them(kwargs, word):
    X = low_rank(40, 2, 4, 0)
    args = {"noise_std": 0.1, **kwargs}
    with pytest.raises(InputError, match=word):
        tune(PCADenoiser(), X, **args)


def test_bad_data_and_estimator():
    with pytest.raises(InputError, match="X"):
        tune(PCADenoiser(), np.array([[1.0, np.nan]] * 10), 0.1)
    with pytest.raises(InputError, match="estimator"):
        tune(object(), np.zeros((10, 2)), 0.1)
    with pytest.raises(InputError, match="frames"):
        tune(PCADenoiser(), np.zeros((3, 2)), 0.1)


def test_module_and_attribute_access():
    import gkpca.tuning as mod

    assert gkpca.tune is mod.tune
    assert gkpca.tune_levels is mod.tune_levels


# --------------------------------------------------------------------------- scikit-learn
def test_score_works_with_grid_search_cv_for_gkpca():
    pytest.importorskip("sklearn")
    from sklearn.model_selection import GridSearchCV, KFold

    clean = low_rank(120, 2, 6, 0)
    noisy = clean + 0.3 * np.random.default_rng(0).normal(size=clean.shape)
    search = GridSearchCV(
        GreedyKernelPCADenoiser(sigma=4.0, fraction=0.5),
        {"n_components": [1, 2, 6]},
        cv=KFold(3),
    ).fit(noisy, clean)
    assert search.best_params_["n_components"] in (1, 2, 6)
    est = search.best_estimator_
    assert est.fraction == 0.5
    assert search.score(noisy, clean) == pytest.approx(
        -gkpca.mean_squared_error(clean, est.denoise(noisy))
    )


def test_windowed_estimators_are_evaluated_on_contiguous_runs():
    if "window" not in PCADenoiser().get_params():
        pytest.skip("this build has no temporal windows")
    from gkpca.tuning import _eval_rows

    block = np.arange(10, 50)
    assert np.array_equal(_eval_rows(block, 8, contiguous=True), np.arange(26, 34))
    assert np.ptp(np.diff(_eval_rows(block, 8))) <= 1 and _eval_rows(block, 8).size == 8
    X = low_rank(120, 2, 5, 0)
    best = tune(
        PCADenoiser(window=3),
        X,
        0.3,
        {"n_components": [1, 2, 4]},
        random_state=0,
        max_eval_frames=20,
    )
    assert best.window == 3 and best.best_params_["n_components"] in (1, 2, 4)
