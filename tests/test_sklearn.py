"""scikit-learn integration: transform/inverse_transform round trips equal denoise, pipelines
de-noise and score end to end, grid search needs a clean target, set_output and feature names,
and scikit-learn's own estimator checks."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import gkpca
from gkpca import GreedyKernelPCADenoiser, InputError, KernelPCADenoiser, PCADenoiser
from gkpca.mocap import procedural

sklearn = pytest.importorskip("sklearn")
from sklearn.model_selection import GridSearchCV, KFold  # noqa: E402
from sklearn.pipeline import Pipeline, make_pipeline  # noqa: E402
from sklearn.preprocessing import StandardScaler  # noqa: E402
from sklearn.utils.estimator_checks import parametrize_with_checks  # noqa: E402


def _walk(seed: int, n: int = 120) -> np.ndarray:
    return procedural.generate("walking", n_frames=n, seed=seed).poses


TRAIN = _walk(0)
CLEAN = _walk(1)
# unit variance would blow up the (near-)constant coordinates of fixed bone offsets
VARYING = np.std(TRAIN, axis=0) > 1e-3
NOISY = CLEAN + np.random.default_rng(3).normal(0.0, 0.5, CLEAN.shape)

ESTIMATORS = {
    "pca": lambda: PCADenoiser(n_components=6),
    "pca-window": lambda: PCADenoiser(n_components=6, window=3),
    "kpca": lambda: KernelPCADenoiser(n_components=12),
    "kpca-window": lambda: KernelPCADenoiser(n_components=12, window=3),
    "kpca-learned": lambda: KernelPCADenoiser(n_components=12, preimage="learned"),
    "kpca-kwok-tsang": lambda: KernelPCADenoiser(n_components=12, preimage="kwok-tsang"),
    "gkpca": lambda: GreedyKernelPCADenoiser(n_components=12, random_state=0),
}


@pytest.mark.parametrize("name", sorted(ESTIMATORS))
def test_inverse_transform_of_transform_is_denoise(name):
    est = ESTIMATORS[name]().fit(TRAIN)
    Z = est.denoise(NOISY)
    assert np.array_equal(est.inverse_transform(est.transform(NOISY)), Z)
    # fit_transform is fit then transform
    Y = ESTIMATORS[name]().fit_transform(TRAIN)
    assert np.array_equal(Y, est.transform(TRAIN))
    assert len(est.get_feature_names_out()) == Y.shape[1]


def test_pca_inverse_transform_maps_any_coordinates_back():
    est = PCADenoiser(n_components=4).fit(TRAIN)
    Y = np.random.default_rng(0).normal(size=(7, 4))
    expected = est.mean_ + Y @ est.components_  # the plain NumPy reconstruction
    assert np.allclose(est.inverse_transform(Y), expected, atol=1e-12)
    # windows: each frame is the mean of its copies in the windows that hold it
    w = 3
    est = PCADenoiser(n_components=4, window=w).fit(TRAIN)
    W = est.mean_ + Y @ est.components_
    d = TRAIN.shape[1]
    frames = [
        np.mean([W[i, (t - i) * d : (t - i + 1) * d] for i in range(len(W)) if 0 <= t - i < w], 0)
        for t in range(len(W) + w - 1)
    ]
    assert np.allclose(est.inverse_transform(Y), np.array(frames), atol=1e-12)


def test_learned_preimage_inverts_foreign_coordinates_and_fixed_point_refuses():
    est = KernelPCADenoiser(n_components=12, preimage="learned").fit(TRAIN)
    Y = est.transform(NOISY).copy()
    Y[0, 0] += 1e-3  # not the output of the last transform
    Z = est.inverse_transform(Y)
    assert np.allclose(Z[1:], est.denoise(NOISY)[1:], atol=1e-9)
    fp = KernelPCADenoiser(n_components=12).fit(TRAIN)
    with pytest.raises(InputError, match="preimage='learned'"):
        fp.inverse_transform(Y)
    with pytest.raises(InputError, match="expecting 12 features"):
        fp.inverse_transform(Y[:, :5])


@pytest.mark.parametrize("name", ["pca", "kpca", "gkpca"])
def test_a_pipeline_with_a_scaler_denoises_and_scores_end_to_end(name):
    train, clean, noisy = TRAIN[:, VARYING], CLEAN[:, VARYING], NOISY[:, VARYING]
    pipe = make_pipeline(StandardScaler(), ESTIMATORS[name]()).fit(train)
    # manually: scale, de-noise, unscale
    scaler = StandardScaler().fit(train)
    den = ESTIMATORS[name]().fit(scaler.transform(train))
    manual = scaler.inverse_transform(den.denoise(scaler.transform(noisy)))
    got = pipe.inverse_transform(pipe.transform(noisy))
    assert np.allclose(got, manual, rtol=0, atol=1e-10)
    # a centring pipeline de-noises well in the original units
    centred = make_pipeline(StandardScaler(with_std=False), ESTIMATORS[name]()).fit(TRAIN)
    err = gkpca.mean_squared_error(centred.inverse_transform(centred.transform(NOISY)), CLEAN)
    assert err < 0.5 * gkpca.mean_squared_error(NOISY, CLEAN)
    # scoring a pipeline: the scorer adds noise to clean poses and scores in the input units
    scorer = gkpca.make_denoise_scorer(0.5, random_state=7)
    noisy7 = clean + np.random.default_rng(7).normal(size=clean.shape) * 0.5
    expected = gkpca.mean_squared_error(pipe.inverse_transform(pipe.transform(noisy7)), clean)
    assert scorer(pipe, clean) == pytest.approx(-expected, rel=1e-12)
    # a Pipeline's own score would compare with the target unscaled: refused
    with pytest.raises(InputError, match="called by a Pipeline"):
        pipe.score(noisy, clean)
    search = GridSearchCV(pipe, {f"{pipe.steps[-1][0]}__n_components": [2, 4]}, cv=KFold(2))
    with pytest.raises(ValueError, match="called by a Pipeline"):
        search.fit(noisy, clean)
    # the scorer is the same as scaling, de-noising and unscaling by hand
    assert scorer(pipe, clean) == pytest.approx(
        -gkpca.mean_squared_error(
            scaler.inverse_transform(den.denoise(scaler.transform(noisy7))), clean
        ),
        rel=1e-9,
    )


def test_grid_search_without_a_clean_target_raises_a_clear_error():
    search = GridSearchCV(KernelPCADenoiser(), {"n_components": [4, 8]}, cv=KFold(3))
    with pytest.raises(ValueError, match="make_denoise_scorer"):
        search.fit(TRAIN)
    with pytest.raises(InputError, match="needs the clean poses X_clean"):
        KernelPCADenoiser(n_components=4).fit(TRAIN).score(NOISY)


def test_grid_search_with_the_denoise_scorer_picks_the_best_held_out_setting():
    grid = {"n_components": [2, 8, 24]}
    scorer = gkpca.make_denoise_scorer(0.5, random_state=1)
    search = GridSearchCV(KernelPCADenoiser(), grid, scoring=scorer, cv=KFold(3)).fit(TRAIN)
    # the oracle: the same folds and noise by hand
    means = []
    for k in grid["n_components"]:
        scores = []
        for tr, te in KFold(3).split(TRAIN):
            est = KernelPCADenoiser(n_components=k).fit(TRAIN[tr])
            clean = TRAIN[te]
            noisy = clean + np.random.default_rng(1).normal(size=clean.shape) * 0.5
            scores.append(-np.mean(np.sum((est.denoise(noisy) - clean) ** 2, axis=1)))
        means.append(np.mean(scores))
    assert np.allclose(search.cv_results_["mean_test_score"], means, rtol=1e-12)
    assert search.best_params_["n_components"] == grid["n_components"][int(np.argmax(means))]
    # a pipeline is grid-searched the same way
    pipe = Pipeline([("scale", StandardScaler()), ("den", KernelPCADenoiser())])
    s2 = GridSearchCV(pipe, {"den__n_components": [2, 24]}, scoring=scorer, cv=KFold(3))
    assert np.all(np.isfinite(s2.fit(TRAIN).cv_results_["mean_test_score"]))


def test_fit_on_noisy_and_clean_trains_on_the_clean_poses():
    est = KernelPCADenoiser(n_components=8).fit(NOISY, CLEAN)
    assert np.array_equal(est.X_fit_, CLEAN)
    search = GridSearchCV(KernelPCADenoiser(), {"n_components": [2, 8]}, cv=KFold(3))
    search.fit(NOISY, CLEAN)
    assert np.array_equal(search.best_estimator_.X_fit_, CLEAN)
    assert np.all(np.isfinite(search.cv_results_["mean_test_score"]))
    # a 1-D target (what scikit-learn's checks pass to transformers) is ignored
    est = KernelPCADenoiser(n_components=8).fit(NOISY, np.arange(len(NOISY)))
    assert np.array_equal(est.X_fit_, NOISY)


def test_set_output_and_feature_names():
    pd = pytest.importorskip("pandas")
    motion = procedural.generate("walking", n_frames=80, seed=0)
    df = pd.DataFrame(motion.poses, columns=motion.pose_columns)
    est = KernelPCADenoiser(n_components=5).set_output(transform="pandas").fit(df)
    assert list(est.feature_names_in_) == list(motion.pose_columns)
    Y = est.transform(df)
    assert isinstance(Y, pd.DataFrame)
    assert list(Y.columns) == [f"kernelpcadenoiser{i}" for i in range(5)]
    Z = est.denoise(df)
    assert isinstance(Z, pd.DataFrame) and list(Z.columns) == list(motion.pose_columns)
    assert np.array_equal(Z.to_numpy(), est.set_output(transform="default").denoise(df))
    est.set_output(transform="pandas")
    back = est.inverse_transform(Y)
    assert list(back.columns) == list(motion.pose_columns)
    assert np.array_equal(back.to_numpy(), Z.to_numpy())
    with pytest.raises(ValueError, match="feature names should match"):
        est.transform(df.rename(columns={df.columns[0]: "other"}))
    # a NumPy fit has no feature names
    assert not hasattr(KernelPCADenoiser(n_components=5).fit(motion.poses), "feature_names_in_")


def test_sparse_input_is_refused_clearly():
    sp = pytest.importorskip("scipy.sparse")
    with pytest.raises(InputError, match="Sparse data was passed for X"):
        KernelPCADenoiser().fit(sp.csr_matrix(TRAIN))


def test_n_iter_is_the_fixed_points_iterations_of_the_last_denoise():
    est = KernelPCADenoiser(n_components=8).fit(TRAIN)
    assert not hasattr(est, "n_iter_")
    est.denoise(NOISY)
    assert est.n_iter_ == int(est.denoise_info_.n_iter.max()) >= 1
    est.denoise(NOISY[:3])
    assert est.n_iter_ == int(est.denoise_info_.n_iter.max())


def test_one_sample_fits_are_refused_by_name():
    with pytest.raises(InputError, match="n_samples = 1"):
        GreedyKernelPCADenoiser().fit(TRAIN[:1])
    with pytest.raises(InputError, match="1 window of 4 frames"):
        KernelPCADenoiser(window=4).fit(TRAIN[:4])


def test_denoise_info_has_a_short_repr():
    est = KernelPCADenoiser(n_components=8).fit(TRAIN)
    est.denoise(NOISY)
    text = repr(est.denoise_info_)
    info = est.denoise_info_
    assert "\n" not in text and len(text) < 160
    assert f"poses={len(NOISY)}" in text and f"converged={info.n_converged}" in text
    assert f"mean_iter={np.mean(info.n_iter):.4g}" in text


# scikit-learn's estimator checks. ``score(X_noisy, X_clean)`` needs the clean poses where
# scikit-learn's convention is ``score(X, y=None)``: these checks call ``score(X, y)`` with a
# 1-D label vector (directly, or through a Pipeline) and cannot pass.
SCORE_CONVENTION = (
    "score(X_noisy, X_clean) needs the clean poses (2-D, the shape of X), where scikit-learn's "
    "convention is score(X, y=None) with an optional 1-D y"
)
EXPECTED_FAILED = {
    "check_fit_score_takes_y": SCORE_CONVENTION,
    "check_pipeline_consistency": SCORE_CONVENTION + " (the check scores a Pipeline with a 1-D y)",
}
# Not a score entry: ``max_iter`` of the kernel de-noisers caps the per-pose fixed point of
# ``denoise``; ``fit`` runs no iteration it would count, so ``n_iter_`` (the fixed point's
# iterations) is set by ``denoise``. scikit-learn exempts its own KernelPCA from this check by
# name (``external_solver`` in ``_yield_transformer_checks``) for the same reason.
N_ITER = (
    "max_iter caps the fixed point of denoise, not an iteration of fit; n_iter_ is set by "
    "denoise (scikit-learn exempts its KernelPCA from this check)"
)


def _expected_failed(est):
    out = dict(EXPECTED_FAILED)
    if hasattr(est, "max_iter"):
        out["check_transformer_n_iter"] = N_ITER
    return out


with warnings.catch_warnings():  # "does not inherit from BaseEstimator": by design
    warnings.simplefilter("ignore", UserWarning)
    _checks = parametrize_with_checks(
        [
            PCADenoiser(n_components=2),
            KernelPCADenoiser(n_components=2),
            GreedyKernelPCADenoiser(n_components=2, random_state=0),
        ],
        expected_failed_checks=_expected_failed,
    )


@_checks
def test_scikit_learn_estimator_checks(estimator, check):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=FutureWarning)
        check(estimator)
