"""The further pre-images: learned (kernel ridge regression), Kwok–Tsang, and the
input-space regularised fixed point, against NumPy oracles and constructed cases; their
parameters on both kernel estimators, model files, and the learned pre-image on real boxing.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gkpca
from gkpca import GreedyKernelPCADenoiser, InputError, KernelPCADenoiser

ESTIMATORS = [KernelPCADenoiser, GreedyKernelPCADenoiser]


def _gauss(A, B, s):
    d2 = np.maximum(np.sum(A**2, 1)[:, None] + np.sum(B**2, 1)[None, :] - 2 * A @ B.T, 0.0)
    return np.exp(-d2 / (2 * s * s))


def _curve(n=120, seed=0, noise=0.0):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    X = np.c_[np.cos(t), np.sin(t), 0.5 * np.sin(2 * t), 0.3 * np.cos(3 * t)]
    if noise:
        X = X + np.random.default_rng(seed).normal(scale=noise, size=X.shape)
    return X


def _median(A):
    d = np.sqrt(np.maximum(np.sum((A[:, None] - A[None]) ** 2, -1), 0.0))
    return float(np.median(d[np.triu_indices(len(A), 1)]))


# ------------------------------------------------------------------------------ learned
@pytest.mark.parametrize("cls", ESTIMATORS)
def test_learned_matches_closed_form_krr(cls):
    X = _curve(90)
    noisy = _curve(90, seed=1, noise=0.1)
    est = cls(n_components=6, sigma=0.8, preimage="learned", preimage_alpha=1e-2).fit(X)
    B = est.X_fit_  # the basis frames (all N for KPCA, the M selected ones for GKPCA)
    beta = est.transform(B)
    s = 2.0 * _median(beta)  # the documented default width
    assert est.preimage_sigma_ == pytest.approx(s, rel=1e-12)
    mean = B.mean(0)
    W = np.linalg.solve(_gauss(beta, beta, s) + 1e-2 * np.eye(len(B)), B - mean)
    want = mean + _gauss(est.transform(noisy), beta, s) @ W
    Z, info = est.denoise(noisy, return_info=True)
    np.testing.assert_allclose(Z, want, atol=1e-8)
    assert (info.n_iter == 0).all() and info.converged.all() and not info.flagged.any()
    # the diagnostics are the feature distances of the returned poses
    np.testing.assert_allclose(info.feature_distance, _feature_distance(est, noisy, Z), atol=1e-9)


def _feature_distance(est, X, Z):
    """|Phi(z) - P Phi(x)|^2 from the expansion: 1 - 2 g.k(z, B) + g K_BB g."""
    g = est.expansion(X)
    B = est.X_fit_
    s = est.sigma_
    kz = _gauss(Z, B, s)
    return np.maximum(
        1 - 2 * np.sum(g * kz, 1) + np.einsum("ij,jk,ik->i", g, _gauss(B, B, s), g), 0
    )


def test_learned_own_width_and_mean_handling():
    X = _curve(80) + 5.0  # far from the origin: a regression of raw poses would pull to 0
    est = KernelPCADenoiser(
        n_components=8, sigma=1.0, preimage="learned", preimage_sigma=0.3, preimage_alpha=1e-8
    ).fit(X)
    assert est.preimage_sigma_ == 0.3
    # a training pose is (nearly) its own pre-image with a tiny ridge
    np.testing.assert_allclose(est.denoise(X), X, atol=1e-4)
    # coordinates far from every training one map to the mean pose, not to the origin
    learned = est._learned()
    far = learned.predict(np.full((1, learned.n_components), 1e3))
    np.testing.assert_allclose(far[0], X.mean(0), atol=1e-12)


def test_learned_params_change_without_refit_and_persist(tmp_path):
    X = _curve(100)
    noisy = _curve(100, seed=3, noise=0.1)
    est = KernelPCADenoiser(n_components=6, sigma=0.8, preimage="learned").fit(X)
    a = est.denoise(noisy)
    est.set_params(preimage_alpha=1e-1)
    b = est.denoise(noisy)
    assert not np.allclose(a, b)
    fresh = KernelPCADenoiser(
        n_components=6, sigma=0.8, preimage="learned", preimage_alpha=1e-1
    ).fit(X)
    np.testing.assert_array_equal(b, fresh.denoise(noisy))
    p = tmp_path / "learned.gkpca"
    est.save(p)
    back = gkpca.load(p)
    assert back.get_params() == est.get_params()
    np.testing.assert_array_equal(back.denoise(noisy), b)
    assert back.preimage_sigma_ == est.preimage_sigma_


# ------------------------------------------------------------------------------ Kwok–Tsang
def _np_kpca_gamma(B, s, k, Y):
    """Kernel PCA in plain NumPy, independent of gkpca: the centred Gram matrix's top ``k``
    eigenvectors, scaled to unit feature-space norm, and the expansion ``P Phi(y) = sum_i
    g_i Phi(b_i)`` (the mean ``1/N`` plus the centred axes) of every row of ``Y``."""
    N = len(B)
    K = _gauss(B, B, s)
    H = np.eye(N) - 1.0 / N
    w, V = np.linalg.eigh(H @ K @ H)
    top = np.argsort(w)[::-1][:k]
    A = V[:, top] / np.sqrt(w[top])
    Ky = _gauss(Y, B, s)
    beta = (Ky - K.mean(0) - Ky.mean(1)[:, None] + K.mean()) @ A
    return K, 1.0 / N + beta @ (H @ A).T


def _kt_oracle(B, s, k, X_noisy, n_neighbors, rtol=1e-3):
    """Kwok & Tsang (2004) in NumPy from scratch: feature distances |P Phi(x) - Phi(b_i)|^2
    to the training poses, the Gaussian's inverse d^2 = -2 s^2 log(1 - d~^2 / 2), then the
    paper's SVD localisation: the centred neighbours X H = U L V^T, Z = L V^T, d0^2 the
    squared column norms of Z, z = -1/2 L^-1 V^T (d^2 - d0^2), pre-image U z + mean. The
    singular directions with L^2 below ``rtol`` of the largest are not used (the documented
    threshold)."""
    K, G = _np_kpca_gamma(B, s, k, X_noisy)
    out = np.empty_like(X_noisy)
    for r, g in enumerate(G):
        fd = 1.0 - 2 * K @ g + g @ K @ g
        nn = np.lexsort((np.arange(len(B)), fd))[:n_neighbors]
        d2 = -2 * s * s * np.log(1 - fd[nn] / 2)
        mean = B[nn].mean(0)
        U, L, Vt = np.linalg.svd((B[nn] - mean).T, full_matrices=False)
        d0 = np.sum((L[:, None] * Vt) ** 2, 0)
        keep = L**2 > rtol * L[0] ** 2
        z = -0.5 * (Vt[keep] @ (d2 - d0)) / L[keep]
        out[r] = mean + U[:, keep] @ z
    return out


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_kwok_tsang_matches_numpy(cls):
    X = _curve(100)
    noisy = _curve(40, seed=2, noise=0.08)
    est = cls(n_components=8, sigma=0.7, preimage="kwok-tsang", n_neighbors=6).fit(X)
    Z, info = est.denoise(noisy, return_info=True)
    B = est.X_fit_  # every training pose for KPCA, the selected ones for GKPCA
    if cls is KernelPCADenoiser:
        np.testing.assert_allclose(Z, _kt_oracle(B, est.sigma_, 8, noisy, 6), atol=1e-7)
    assert (info.n_iter == 0).all() and not info.flagged.any()
    np.testing.assert_allclose(info.feature_distance, _feature_distance(est, noisy, Z), atol=1e-9)


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n_neighbors=st.integers(2, 40),
    k=st.integers(2, 30),
    sigma=st.floats(0.5, 3.0),
    level=st.floats(0.0, 0.3),
)
def test_kwok_tsang_matches_independent_numpy(seed, n_neighbors, k, sigma, level):
    # a wobbly closed curve in 6-D, noisy poses around it; KPCA and the pre-image both
    # recomputed in NumPy from scratch
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 2 * np.pi, 60))
    X = np.c_[np.cos(t), np.sin(t), np.sin(2 * t), np.cos(3 * t), 0.5 * t, rng.normal(0, 0.1, 60)]
    noisy = X[::3] + rng.normal(0, level, X[::3].shape)
    est = KernelPCADenoiser(
        n_components=k, sigma=sigma, preimage="kwok-tsang", n_neighbors=n_neighbors
    ).fit(X)
    Z, info = est.denoise(noisy, return_info=True)
    if info.flagged.any():  # the log guard left a neighbour out: not the oracle's case
        return
    want = _kt_oracle(X, sigma, k, noisy, n_neighbors)
    scale = np.abs(want).max() + 1.0
    np.testing.assert_allclose(Z, want, atol=1e-6 * scale)


def test_kwok_tsang_localisation_keeps_the_neighbourhood_directions():
    # the poses span 6 directions with spreads 1 .. 0.07 (eigenvalue ratios down to 5e-3):
    # given exact distances (every axis, training poses) the pre-image must use every one of
    # them, so a pose is its own pre-image; a threshold of 10 % of the largest spread (the old
    # bug) loses the small directions and misses by about their spread
    rng = np.random.default_rng(3)
    spreads = np.array([1.0, 0.7, 0.5, 0.3, 0.15, 0.07])
    X = rng.normal(size=(50, 6)) * spreads
    est = KernelPCADenoiser(n_components=49, sigma=2.0, preimage="kwok-tsang", n_neighbors=30).fit(
        X
    )
    Z = est.denoise(X[:10])
    np.testing.assert_allclose(Z, X[:10], atol=1e-4)


def test_kwok_tsang_training_pose_and_start():
    # a lattice: with every axis P Phi(b_i) = Phi(b_i), and every neighbourhood spans 3-D
    X = np.array(list(itertools.product(range(4), repeat=3)), dtype=float)
    for nn in (4, 7):
        est = KernelPCADenoiser(n_components=63, sigma=1.5, preimage="kwok-tsang", n_neighbors=nn)
        np.testing.assert_allclose(est.fit(X).denoise(X), X, atol=1e-9)
    # as the fixed point's start
    Xc = _curve(120)
    noisy = _curve(120, seed=5, noise=0.1)
    fp = KernelPCADenoiser(n_components=8, sigma=0.6, init="kwok-tsang").fit(Xc)
    Z, info = fp.denoise(noisy, return_info=True)
    assert info.converged.all() and info.n_iter.max() > 0
    assert gkpca.mean_squared_error(Xc, Z) < gkpca.mean_squared_error(Xc, noisy)


# ------------------------------------------------------------------- regularised fixed point
@pytest.mark.parametrize("cls", ESTIMATORS)
def test_lambda_zero_is_the_seed_and_huge_lambda_the_input(cls):
    X = _curve(100)
    noisy = _curve(100, seed=6, noise=0.15)
    seed = cls(n_components=8, sigma=0.7).fit(X)
    Z0, i0 = seed.denoise(noisy, return_info=True)
    # the engine's regularised entry with lam = 0 is the seed's iteration (the regularised
    # loop itself is checked bitwise against the seed's in the Rust tests of preimages.rs)
    kw = seed._preimage_kwargs()
    Z1, raw = seed._model.denoise_with(noisy, preimage="fixed-point", lam=0.0, **kw)
    np.testing.assert_array_equal(Z0, Z1)
    np.testing.assert_array_equal(i0.n_iter, raw["n_iter"])
    # ... and that iteration is Mika et al.'s fixed point: a plain NumPy oracle over the
    # model's expansion (independent of the engine's batched loop).
    step_tol = {"preimage_tol" if cls is GreedyKernelPCADenoiser else "tol": 1e-12}
    tight = cls(n_components=8, sigma=0.7, max_iter=2000, **step_tol).fit(X)
    B = tight.X_fit_
    g = tight.expansion(noisy)
    Zt = tight.denoise(noisy)
    for r in range(len(noisy)):
        z = noisy[r].copy()
        for _ in range(2000):
            w = g[r] * _gauss(z[None], B, 0.7)[0]
            z = (w @ B) / w.sum()
        np.testing.assert_allclose(Zt[r], z, atol=1e-8)
    big = cls(n_components=8, sigma=0.7, preimage_lambda=1e12).fit(X)
    np.testing.assert_allclose(big.denoise(noisy), noisy, atol=1e-8)
    mid = cls(n_components=8, sigma=0.7, preimage_lambda=0.5).fit(X).denoise(noisy)
    assert np.sum((mid - noisy) ** 2) < np.sum((Z0 - noisy) ** 2)


def test_regularised_fixed_point_matches_numpy():
    X = _curve(60)
    noisy = _curve(20, seed=7, noise=0.1)
    lam, s = 0.3, 0.7
    est = KernelPCADenoiser(n_components=6, sigma=s, preimage_lambda=lam, tol=1e-12).fit(X)
    Z = est.denoise(noisy)
    g = est.expansion(noisy)
    for r in range(len(noisy)):
        z = noisy[r].copy()
        for _ in range(500):
            w = g[r] * _gauss(z[None], X, s)[0]
            z = (w @ X + lam * s * s * noisy[r]) / (w.sum() + lam * s * s)
        np.testing.assert_allclose(Z[r], z, atol=1e-9)


# ------------------------------------------------------------------------- parameters
@pytest.mark.parametrize("cls", ESTIMATORS)
@pytest.mark.parametrize(
    ("params", "name"),
    [
        ({"preimage": "newton"}, "preimage"),
        ({"preimage_lambda": -1.0}, "preimage_lambda"),
        ({"preimage_lambda": float("nan")}, "preimage_lambda"),
        ({"n_neighbors": 0}, "n_neighbors"),
        ({"preimage_alpha": 0.0}, "preimage_alpha"),
        ({"preimage_sigma": -2.0}, "preimage_sigma"),
        ({"init": "random"}, "init"),
    ],
)
def test_bad_preimage_params_name_themselves(cls, params, name):
    with pytest.raises(InputError, match=name) as e:
        cls(n_components=3, **params).fit(_curve(30))
    assert isinstance(e.value, ValueError)


def test_params_are_ordinary_estimator_params():
    from sklearn.base import clone

    est = GreedyKernelPCADenoiser(
        preimage="kwok-tsang", n_neighbors=7, preimage_lambda=0.1, window=3, preimage_alpha=0.5
    )
    c = clone(est)
    assert c.get_params() == est.get_params()
    assert {
        "preimage",
        "preimage_lambda",
        "n_neighbors",
        "preimage_sigma",
        "preimage_alpha",
    } <= set(KernelPCADenoiser().get_params())


@pytest.mark.parametrize("preimage", ["fixed-point", "learned", "kwok-tsang"])
def test_prefix_hook_equals_a_smaller_model_axis_count(preimage):
    """The tuner's fast path: ``_denoise_prefix(X, k)`` de-noises with the first k axes."""
    X = _curve(80)
    noisy = _curve(80, seed=8, noise=0.1)
    est = KernelPCADenoiser(n_components=10, sigma=0.8, preimage=preimage, window=2).fit(X)
    full = est._denoise_prefix(noisy, 10)
    np.testing.assert_allclose(full, est.denoise(noisy), atol=1e-12)
    part = est._denoise_prefix(noisy, 4)
    assert part.shape == noisy.shape and not np.allclose(part, full)


# ------------------------------------------------------------------------------ real data
def test_learned_preimage_on_cmu_boxing(cmu_dir):
    """Boxing 13_17 (every 8th frame): train on the first half, de-noise the second; the
    pre-image parameters chosen on a hold-out of the training half only."""
    from gkpca import mocap

    box = mocap.load(cmu_dir / "13_17.amc", skeleton=cmu_dir / "13.asf").poses
    half = box.shape[0] // 2
    train, test = box[:half:8], box[half::8]
    noise = 0.5 * float(train.std(axis=0).mean())
    n_fit = int(0.75 * len(train))
    fit_part, held = train[:n_fit], train[n_fit:]
    held_noisy = held + np.random.default_rng(1).normal(scale=noise, size=held.shape)
    noisy = test + np.random.default_rng(2).normal(scale=noise, size=test.shape)
    mse = gkpca.mean_squared_error
    sig = 2.0 * gkpca.median_distance(fit_part)
    scores = {}
    for alpha in (1e-4, 1e-2):
        for factor in (1.0, 2.0, 4.0):
            est = KernelPCADenoiser(n_components=64, sigma=sig, preimage="learned")
            est.fit(fit_part)
            width = factor * est.preimage_sigma_ / 2.0
            est.set_params(preimage_sigma=width, preimage_alpha=alpha)
            scores[alpha, factor] = mse(held, est.denoise(held_noisy))
    alpha, factor = min(scores, key=scores.get)
    sig = 2.0 * gkpca.median_distance(train)
    fp = KernelPCADenoiser(n_components=64, sigma=sig).fit(train)
    learned = KernelPCADenoiser(n_components=64, sigma=sig, preimage="learned").fit(train)
    learned.set_params(preimage_sigma=factor * learned.preimage_sigma_ / 2.0, preimage_alpha=alpha)
    err = {
        "noisy": mse(test, noisy),
        "fixed-point": mse(test, fp.denoise(noisy)),
        "learned": mse(test, learned.denoise(noisy)),
        "pca": mse(test, gkpca.PCADenoiser(n_components=24).fit(train).denoise(noisy)),
    }
    print(f"\nCMU boxing 13_17 ({len(train)} train, {len(test)} test frames): {err}")
    assert err["learned"] < 0.5 * err["noisy"]
    assert err["learned"] < err["pca"]
    assert err["learned"] < 1.25 * err["fixed-point"]
