"""(e) The engine against a plain NumPy implementation written here, independently.

The oracle below builds every kernel matrix with explicit differences and products (no GEMM
trick), centres with explicit means, takes eigenpairs from ``np.linalg.eigh`` with the same
sign rule, and runs the fixed-point pre-image with the documented start, tolerance and stopping
rule. Everything gkpca computes (alpha, beta, gamma, feature-space errors, pre-images and their
diagnostics, PCA) must agree with it to 1e-8 relative.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import gkpca
from gkpca import _core

RTOL = 1e-8
EIGEN_RTOL = 1e-10  # documented: eigenvalues <= 1e-10 * lambda_max are dropped


# --------------------------------------------------------------------------------------------
# The oracle
# --------------------------------------------------------------------------------------------
def naive_kernel(A, B, kernel="gaussian", sigma=1.0, degree=3, gamma=1.0, coef0=1.0):
    """k(a_i, b_j) from explicit differences / products, broadcasting, no A @ B.T."""
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    if kernel == "gaussian":
        d2 = ((A[:, None, :] - B[None, :, :]) ** 2).sum(axis=-1)
        return np.exp(-d2 / (2.0 * sigma**2))
    dot = (A[:, None, :] * B[None, :, :]).sum(axis=-1)
    if kernel == "linear":
        return dot
    if kernel == "polynomial":
        return (gamma * dot + coef0) ** degree
    raise AssertionError(kernel)


def sign_fix(V):
    """Flip each column so that its largest-magnitude entry (first on ties) is positive."""
    V = V.copy()
    for j in range(V.shape[1]):
        i = int(np.argmax(np.abs(V[:, j])))  # argmax returns the first maximum
        if V[i, j] < 0:
            V[:, j] = -V[:, j]
    return V


class OracleKPCA:
    """Kernel PCA and the fixed-point pre-image in plain NumPy."""

    def __init__(self, X, k, **kern):
        self.X = np.asarray(X, dtype=np.float64)
        self.kern = kern
        n = self.X.shape[0]
        K = naive_kernel(self.X, self.X, **kern)
        self.K = K
        self.m = K.mean(axis=0)
        self.kbar = K.mean()
        one = np.ones(n)
        Kc = K - np.outer(one, self.m) - np.outer(self.m, one) + self.kbar
        w, V = np.linalg.eigh(Kc)
        w, V = w[::-1], V[:, ::-1]
        self.all_eigenvalues = w
        lmax = max(w[0], 0.0)
        w, V = w[:k], V[:, :k]
        keep = 0
        while keep < len(w) and w[keep] > EIGEN_RTOL * lmax and w[keep] > 0:
            keep += 1
        self.eigenvalues = w[:keep]
        self.V = sign_fix(V[:, :keep])
        self.alpha = self.V / np.sqrt(self.eigenvalues)

    def k(self, Y):
        return naive_kernel(Y, self.X, **self.kern)

    def beta(self, Y, n_components=None):
        ky = self.k(Y)
        kyc = ky - ky.mean(axis=1, keepdims=True) - self.m[None, :] + self.kbar
        a = self.alpha if n_components is None else self.alpha[:, :n_components]
        return kyc @ a

    def gamma(self, Y):
        b = self.beta(Y)
        n = self.X.shape[0]
        return b @ self.alpha.T + (1.0 - b @ self.alpha.sum(axis=0))[:, None] / n

    def feature_space_error(self, Y, n_components=None):
        ky = self.k(Y)
        kyy = np.array([naive_kernel(y[None], y[None], **self.kern)[0, 0] for y in Y])
        b = self.beta(Y, n_components)
        return kyy - 2.0 * ky.mean(axis=1) + self.kbar - (b**2).sum(axis=1)

    def feature_distance(self, Z, G):
        """|Phi(z) - sum_i g_i Phi(x_i)|^2 from kernel values alone."""
        kz = self.k(Z)
        kzz = np.array([naive_kernel(z[None], z[None], **self.kern)[0, 0] for z in Z])
        return kzz - 2.0 * (kz * G).sum(axis=1) + np.einsum("bi,ij,bj->b", G, self.K, G)

    def spread(self):
        c = self.X - self.X.mean(axis=0)
        return float(np.sqrt((c**2).sum(axis=1).mean()))

    def nearest(self, y):
        return int(np.argmin(((self.X - y) ** 2).sum(axis=1)))

    def preimage(self, Y, max_iter=500, tol=1e-7, init="input"):
        """The fixed point z <- sum g_i k(z,x_i) x_i / sum g_i k(z,x_i); returns poses,
        iteration counts and converged flags. Asserts the collapse guard is never needed."""
        G = self.gamma(Y)
        step_tol = tol * self.spread()
        Z, iters, conv = [], [], []
        for y, g in zip(Y, G, strict=True):
            z = y.copy() if init == "input" else self.X[self.nearest(y)].copy()
            done, t = False, 0
            for t in range(1, max_iter + 1):  # noqa: B007 - t is used after the loop
                w = g * self.k(z[None])[0]
                den = w.sum()
                assert abs(den) > 1e-8 * np.abs(w).sum(), "oracle: denominator collapsed"
                znew = (w[:, None] * self.X).sum(axis=0) / den
                step = np.sqrt(((znew - z) ** 2).sum())
                z = znew
                if step <= step_tol:
                    done = True
                    break
            Z.append(z)
            iters.append(t)
            conv.append(done)
        return np.array(Z), np.array(iters), np.array(conv)


def assert_rel(actual, expected, rtol=RTOL, what=""):
    """max|actual - expected| <= rtol * max|expected| (scale-aware, per array)."""
    actual = np.asarray(actual)
    expected = np.asarray(expected)
    assert actual.shape == expected.shape, (what, actual.shape, expected.shape)
    scale = max(float(np.abs(expected).max(initial=0.0)), np.finfo(float).tiny)
    err = float(np.abs(actual - expected).max(initial=0.0))
    assert err <= rtol * scale, f"{what}: max error {err:.3g} > {rtol:g} * {scale:.3g}"


def assert_cols_rel(actual, expected, rtol=RTOL, what=""):
    """Column-wise ``assert_rel`` (alpha columns scale as 1/sqrt(lambda))."""
    assert actual.shape == expected.shape, (what, actual.shape, expected.shape)
    for j in range(expected.shape[1]):
        assert_rel(actual[:, j], expected[:, j], rtol, f"{what} column {j}")


def min_rel_gap(values, k):
    """Smallest gap among the first k + 1 eigenvalues, relative to the largest."""
    v = np.asarray(values[: k + 1])
    return float(np.min(-np.diff(v)) / v[0]) if len(v) > 1 else np.inf


def motion_like(rng, n, d, noise=0.05):
    """A noisy closed curve in R^d: the kind of data gkpca de-noises."""
    t = np.sort(rng.uniform(0.0, 2 * np.pi, n))
    freqs = rng.integers(1, 4, size=d)
    phases = rng.uniform(0, 2 * np.pi, size=d)
    amps = rng.uniform(0.5, 2.0, size=d)
    X = amps * np.sin(np.outer(t, freqs) + phases)
    return X + noise * rng.normal(size=X.shape)


# --------------------------------------------------------------------------------------------
# alpha, eigenvalues, beta, gamma, feature-space error
# --------------------------------------------------------------------------------------------
CASES = [
    # (kernel params, n, d, k, seed)
    ({"kernel": "gaussian", "sigma": 1.3}, 40, 5, 6, 0),
    ({"kernel": "gaussian", "sigma": 0.7}, 150, 3, 12, 1),  # several row tiles of 64
    ({"kernel": "linear"}, 30, 6, 4, 2),
    ({"kernel": "polynomial", "degree": 2, "gamma": 0.5, "coef0": 1.0}, 35, 3, 5, 3),
]


def _fit_pair(kern, n, d, k, seed):
    rng = np.random.default_rng(seed)
    X = motion_like(rng, n, d)
    oracle = OracleKPCA(X, k, **kern)
    assert len(oracle.eigenvalues) == k
    gap = min_rel_gap(oracle.all_eigenvalues, k)
    assert gap > 1e-4, f"test data precondition: eigenvalues not well separated ({gap:.2g})"
    est = gkpca.KernelPCADenoiser(n_components=k, eigen_solver="dense", **kern).fit(X)
    return rng, X, oracle, est


@pytest.mark.parametrize(("kern", "n", "d", "k", "seed"), CASES)
def test_fit_and_projection_match_numpy(kern, n, d, k, seed):
    rng, X, oracle, est = _fit_pair(kern, n, d, k, seed)
    assert est.n_components_ == k
    np.testing.assert_array_equal(est.X_fit_, X)
    assert_rel(est.eigenvalues_, oracle.eigenvalues, what="eigenvalues")
    assert_cols_rel(est.alphas_, oracle.alpha, what="alpha")
    Y = np.vstack([X[:7] + 0.1 * rng.normal(size=(7, d)), rng.normal(size=(5, d))])
    for data, name in ((X, "train"), (Y, "new")):
        assert_cols_rel(est.transform(data), oracle.beta(data), what=f"beta {name}")
        assert_rel(est.expansion(data), oracle.gamma(data), what=f"gamma {name}")
        for j in (0, k // 2, None):
            fe = est.feature_space_error(data, n_components=j)
            # The engine clamps at 0: compare on an absolute scale of the kernel values.
            ref = np.maximum(oracle.feature_space_error(data, j), 0.0)
            scale = max(1.0, float(np.abs(oracle.K).max()))
            np.testing.assert_allclose(fe, ref, rtol=0, atol=1e-10 * scale)


@settings(deadline=None)
@given(
    n=st.integers(3, 40),
    d=st.integers(1, 6),
    seed=st.integers(0, 2**32 - 1),
    sigma_factor=st.floats(0.3, 3.0),
    k_frac=st.floats(0.0, 1.0),
)
def test_gaussian_fit_matches_numpy_random(n, d, seed, sigma_factor, k_frac):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, d)) * rng.uniform(0.1, 5.0)
    sigma = sigma_factor * gkpca.median_distance(X)
    full = OracleKPCA(X, n, kernel="gaussian", sigma=sigma)
    k = 1 + int(k_frac * (len(full.eigenvalues) - 1)) if len(full.eigenvalues) else 1
    assume(len(full.eigenvalues) >= k)
    # well separated (and well away from the drop threshold), so that alpha is defined
    assume(min_rel_gap(full.all_eigenvalues, k) > 1e-3)
    assume(full.all_eigenvalues[k - 1] > 1e-6 * full.all_eigenvalues[0])
    oracle = OracleKPCA(X, k, kernel="gaussian", sigma=sigma)
    est = gkpca.KernelPCADenoiser(n_components=k, sigma=sigma, eigen_solver="dense").fit(X)
    assert est.n_components_ == k
    assert_rel(est.eigenvalues_, oracle.eigenvalues, what="eigenvalues")
    assert_cols_rel(est.alphas_, oracle.alpha, what="alpha")
    Y = X + rng.normal(scale=0.3, size=X.shape)
    assert_cols_rel(est.transform(Y), oracle.beta(Y), what="beta")
    assert_rel(est.expansion(Y), oracle.gamma(Y), what="gamma")


def test_default_sigma_is_median_pairwise_distance():
    rng = np.random.default_rng(5)
    X = rng.normal(size=(25, 4))
    d = np.sqrt(((X[:, None, :] - X[None, :, :]) ** 2).sum(-1))
    med = float(np.median(d[np.triu_indices(25, k=1)]))
    est = gkpca.KernelPCADenoiser(n_components=3).fit(X)
    assert est.sigma_ == pytest.approx(med, rel=1e-12)
    assert gkpca.median_distance(X) == pytest.approx(med, rel=1e-12)


# --------------------------------------------------------------------------------------------
# pre-images
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("init", ["input", "nearest"])
@pytest.mark.parametrize(
    ("kern", "n", "d", "k", "seed"), [c for c in CASES if c[0]["kernel"] == "gaussian"]
)
def test_fixed_point_iterates_match_numpy(kern, n, d, k, seed, init):
    """With tol=0 the iteration runs exactly max_iter steps: compare the iterate itself."""
    rng, X, oracle, est = _fit_pair(kern, n, d, k, seed)
    Y = X[rng.permutation(n)[:20]] + 0.2 * rng.normal(size=(20, d))
    for t in (1, 2, 5):
        est.set_params(max_iter=t, tol=0.0, init=init)
        Z, info = est.denoise(Y, return_info=True)
        Zo, it, _ = oracle.preimage(Y, max_iter=t, tol=0.0, init=init)
        assert_rel(Z, Zo, what=f"iterate {t}")
        np.testing.assert_array_equal(info.n_iter, it)
        assert not info.restarted.any() and not info.flagged.any()


@pytest.mark.parametrize("tol", [1e-7, 1e-4])
@pytest.mark.parametrize("init", ["input", "nearest"])
@pytest.mark.parametrize(
    ("kern", "n", "d", "k", "seed"), [c for c in CASES if c[0]["kernel"] == "gaussian"]
)
def test_preimage_matches_numpy_with_stopping_rule(kern, n, d, k, seed, init, tol):
    rng, X, oracle, est = _fit_pair(kern, n, d, k, seed)
    Y = np.vstack([X[rng.permutation(n)[:30]] + 0.2 * rng.normal(size=(30, d)), X[:3]])
    est.set_params(tol=tol, max_iter=500, init=init)
    Z, info = est.denoise(Y, return_info=True)
    Zo, it, conv = oracle.preimage(Y, max_iter=500, tol=tol, init=init)
    np.testing.assert_array_equal(info.n_iter, it)
    np.testing.assert_array_equal(info.converged, conv)
    assert conv.all()  # test data precondition: the iteration converges here
    assert_rel(Z, Zo, what="pre-images")
    assert est.denoise_info_ is info
    # final feature-space distance |Phi(z) - P Phi(x)|^2, from gamma and kernel values alone
    fd = np.maximum(oracle.feature_distance(Zo, oracle.gamma(Y)), 0.0)
    np.testing.assert_allclose(info.feature_distance, fd, rtol=0, atol=1e-10)


def test_preimage_max_iter_caps_and_reports_not_converged():
    rng, X, oracle, est = _fit_pair(*CASES[0])
    Y = X[:10] + 0.5 * rng.normal(size=(10, X.shape[1]))
    est.set_params(max_iter=2, tol=1e-14)
    Z, info = est.denoise(Y, return_info=True)
    Zo, it, conv = oracle.preimage(Y, max_iter=2, tol=1e-14)
    assert not conv.any()  # precondition: two steps are not enough at this tolerance
    np.testing.assert_array_equal(info.n_iter, np.full(10, 2))
    np.testing.assert_array_equal(info.converged, conv)
    assert_rel(Z, Zo, what="capped pre-images")


def test_collapsed_denominator_restarts_from_nearest_training_pose():
    """A pose so far away that every k(z, x_i) underflows: the first step collapses, the
    iteration restarts from the nearest training pose (spending one iteration)."""
    rng, X, oracle, est = _fit_pair(*CASES[0])
    far = X[[4]] + 1e3 * est.sigma_
    Z, info = est.denoise(far, return_info=True)
    assert info.restarted[0] and not info.flagged[0]
    assert np.all(oracle.k(far) == 0.0)  # precondition: the kernel row underflows
    g = oracle.gamma(far)[0]
    z = X[oracle.nearest(far[0])].copy()
    n_iter = 1
    for _ in range(500):
        w = g * oracle.k(z[None])[0]
        znew = (w[:, None] * X).sum(0) / w.sum()
        step = np.sqrt(((znew - z) ** 2).sum())
        z = znew
        n_iter += 1
        if step <= est.tol * oracle.spread():
            break
    assert info.n_iter[0] == n_iter
    assert_rel(Z[0], z, what="restarted pre-image")


def test_linear_kernel_exact_preimage_matches_numpy():
    rng, X, oracle, est = _fit_pair(*CASES[2])
    Y = X[:9] + rng.normal(size=(9, X.shape[1]))
    Z, info = est.denoise(Y, return_info=True)
    assert_rel(Z, oracle.gamma(Y) @ X, what="linear pre-image")
    np.testing.assert_array_equal(info.n_iter, 0)
    assert info.converged.all()


# --------------------------------------------------------------------------------------------
# PCA against an SVD oracle
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("n", "d", "k", "seed"), [(50, 6, 3, 0), (12, 8, 5, 1), (200, 4, 4, 2)])
def test_pca_matches_numpy_svd(n, d, k, seed):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, d)) @ np.diag(np.linspace(3.0, 0.5, d)) + rng.normal(size=d)
    mean = X.mean(axis=0)
    _, S, Vt = np.linalg.svd(X - mean, full_matrices=False)
    assert min_rel_gap(S**2, min(k, len(S) - 1)) > 1e-3  # precondition: separated axes
    comps = sign_fix(Vt[:k].T).T
    var = S[:k] ** 2 / (n - 1)
    est = gkpca.PCADenoiser(n_components=k).fit(X)
    assert_rel(est.mean_, mean, what="mean")
    assert_rel(est.components_, comps, what="components")
    assert_rel(est.explained_variance_, var, what="explained variance")
    Y = rng.normal(size=(15, d)) * 2
    T = (Y - mean) @ comps.T
    assert_rel(est.transform(Y), T, what="pca transform")
    assert_rel(est.denoise(Y), mean + T @ comps, what="pca denoise")


# --------------------------------------------------------------------------------------------
# kernels
# --------------------------------------------------------------------------------------------
KERNELS = [
    {"kernel": "gaussian", "sigma": 0.8},
    {"kernel": "gaussian", "sigma": 3.0},
    {"kernel": "linear"},
    {"kernel": "polynomial", "degree": 3, "gamma": 0.7, "coef0": 1.5},
    {"kernel": "polynomial", "degree": 1, "gamma": 2.0, "coef0": 0.0},
]

small = st.integers(1, 40)
coords = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)


@st.composite
def two_blocks(draw):
    d = draw(st.integers(1, 6))
    A = draw(hnp.arrays(np.float64, (draw(small), d), elements=coords))
    B = draw(hnp.arrays(np.float64, (draw(small), d), elements=coords))
    return A, B


def _kernel_tol(kern, A, B):
    """Absolute tolerance: rounding of the GEMM form |a|^2 + |b|^2 - 2 a.b (or a.b)."""
    na = float(np.sqrt((A**2).sum(1)).max())
    nb = float(np.sqrt((B**2).sum(1)).max())
    if kern["kernel"] == "gaussian":
        return 1e-13 * (1.0 + (na + nb) ** 2 / kern["sigma"] ** 2)
    if kern["kernel"] == "linear":
        return 1e-13 * (1.0 + na * nb)
    g, c, p = kern["gamma"], kern["coef0"], kern["degree"]
    return 1e-13 * p * (1.0 + g * na * nb + c) ** p


@pytest.mark.parametrize("kern", KERNELS, ids=lambda k: str(k))
@settings(deadline=None)
@given(blocks=two_blocks())
def test_kernel_block_matches_naive(kern, blocks):
    A, B = blocks
    K = _core.kernel_block(A, B, **kern)
    ref = naive_kernel(A, B, **kern)
    assert K.shape == (A.shape[0], B.shape[0])
    np.testing.assert_allclose(K, ref, rtol=1e-12, atol=_kernel_tol(kern, A, B))


@pytest.mark.parametrize("kern", KERNELS, ids=lambda k: str(k))
@settings(deadline=None)
@given(
    X=st.integers(1, 6).flatmap(
        lambda d: hnp.arrays(np.float64, st.tuples(small, st.just(d)), elements=coords)
    )
)
def test_gram_symmetric_psd_and_naive(kern, X):
    K = _core.gram(X, **kern)
    n = X.shape[0]
    assert K.shape == (n, n)
    np.testing.assert_array_equal(K, K.T)  # exactly symmetric
    np.testing.assert_allclose(
        K, naive_kernel(X, X, **kern), rtol=1e-12, atol=_kernel_tol(kern, X, X)
    )
    if kern["kernel"] == "gaussian":
        assert np.all(np.diag(K) == 1.0)  # exact unit diagonal
    scale = max(1.0, float(np.abs(K).max()))
    assert np.linalg.eigvalsh(K).min() >= -1e-10 * n * scale


@pytest.mark.parametrize("kern", KERNELS[:3], ids=lambda k: str(k))
def test_gram_and_block_across_tiles(kern):
    """Sizes spanning several 64-row tiles (with a partial last tile)."""
    rng = np.random.default_rng(7)
    X = rng.normal(size=(150, 5))
    Y = rng.normal(size=(131, 5))
    K = _core.gram(X, **kern)
    np.testing.assert_array_equal(K, K.T)
    np.testing.assert_allclose(
        K, naive_kernel(X, X, **kern), rtol=1e-12, atol=_kernel_tol(kern, X, X)
    )
    if kern["kernel"] == "gaussian":
        assert np.all(np.diag(K) == 1.0)
    assert np.linalg.eigvalsh(K).min() >= -1e-10 * 150 * max(1.0, float(np.abs(K).max()))
    KB = _core.kernel_block(Y, X, **kern)
    np.testing.assert_allclose(
        KB, naive_kernel(Y, X, **kern), rtol=1e-12, atol=_kernel_tol(kern, Y, X)
    )
    # the symmetric path agrees with the general block on the same data
    np.testing.assert_allclose(_core.kernel_block(X, X, **kern), K, rtol=1e-14, atol=1e-14)


def test_gaussian_kernel_far_apart_is_zero_not_negative_or_nan():
    A = np.array([[0.0, 0.0], [1e6, 0.0]])
    K = _core.gram(A, kernel="gaussian", sigma=1.0)
    np.testing.assert_array_equal(K, np.eye(2))
    B = np.array([[1e8, 1e8]])
    K2 = _core.kernel_block(A, B, kernel="gaussian", sigma=1.0)
    np.testing.assert_array_equal(K2, np.zeros((2, 1)))
