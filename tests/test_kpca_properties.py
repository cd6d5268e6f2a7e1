"""Hypothesis properties of the reconstruction error (issue 2, tests (a)-(d) and (f)).

(a) linear-kernel KPCA de-noising equals PCA's; (b) the feature-space error never increases
with the number of axes and vanishes on training poses at full rank; (c) with every axis kept,
de-noising a training pose returns it; (d) with non-negative expansion coefficients the
fixed-point step is a mean shift: sum_i gamma_i k(z, x_i) never decreases; (f) results do not
depend on the thread count, and the Lanczos solver agrees with the dense one.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import gkpca

# Coordinates in [-10, 10]; magnitudes below 1e-30 become 0. Poses of ~1e-154 and below make
# kernel entries subnormal, where the dense eigensolver reports NoConvergence and sigma**2
# underflows; that corner is reported to the lead separately, not exercised here.
COORD = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False, allow_subnormal=False).map(
    lambda v: 0.0 if abs(v) < 1e-30 else v
)


@st.composite
def pose_sets(draw, n_min=3, n_max=40, d_max=6, unique=False):
    """A matrix of N poses (3..40) with d values (1..6) each."""
    n = draw(st.integers(n_min, n_max))
    d = draw(st.integers(1, d_max))
    return draw(hnp.arrays(np.float64, (n, d), elements=COORD, unique=unique))


def gaussian_naive(A, B, sigma):
    d2 = ((A[:, None, :] - B[None, :, :]) ** 2).sum(axis=-1)
    return np.exp(-d2 / (2.0 * sigma**2))


def pairwise_distances(X):
    return np.sqrt(((X[:, None, :] - X[None, :, :]) ** 2).sum(axis=-1))


# --------------------------------------------------------------------------------------------
# (a) linear kernel == PCA
# --------------------------------------------------------------------------------------------
@settings(deadline=None)
@given(X=pose_sets(), data=st.data())
def test_linear_kernel_denoising_equals_pca(X, data):
    n, d = X.shape
    Xc = X - X.mean(axis=0)
    s2 = np.linalg.svd(Xc, compute_uv=False) ** 2  # spectrum of Xc Xc^T (nonzero part)
    assume(s2[0] > 1e-6)
    rank = int(np.sum(s2 > 1e-6 * s2[0]))
    k = data.draw(st.integers(1, rank), label="k")
    # a spectral gap between eigenvalues k and k+1, so the k-subspace is well defined
    nxt = s2[k] if k < len(s2) else 0.0
    assume(s2[k - 1] - nxt > 1e-3 * s2[0])
    Y = data.draw(hnp.arrays(np.float64, (data.draw(st.integers(1, 10)), d), elements=COORD))

    kp = gkpca.KernelPCADenoiser(n_components=k, kernel="linear").fit(X)
    pca = gkpca.PCADenoiser(n_components=k).fit(X)
    assert kp.n_components_ == k
    # eigenvalues of the centred Gram matrix are (N - 1) times the covariance's
    np.testing.assert_allclose(
        kp.eigenvalues_, (n - 1) * pca.explained_variance_, rtol=1e-8, atol=1e-10 * s2[0]
    )
    atol = 1e-8 * (1.0 + np.abs(X).max() + np.abs(Y).max())
    for data_set in (X, Y):
        np.testing.assert_allclose(kp.denoise(data_set), pca.denoise(data_set), rtol=0, atol=atol)
    # the linear feature-space error is the squared PCA residual
    resid = ((Y - pca.denoise(Y)) ** 2).sum(axis=1)
    scale = 1.0 + ((Y - X.mean(0)) ** 2).sum(axis=1).max()
    np.testing.assert_allclose(kp.feature_space_error(Y), resid, rtol=0, atol=1e-8 * scale)


# --------------------------------------------------------------------------------------------
# (b) feature-space error is non-increasing in k and ~0 on training poses at full rank
# --------------------------------------------------------------------------------------------
@settings(deadline=None)
@given(
    X=pose_sets(),
    sigma_factor=st.floats(0.2, 4.0),
    kernel=st.sampled_from(["gaussian", "linear"]),
    data=st.data(),
)
def test_feature_space_error_monotone_in_k(X, sigma_factor, kernel, data):
    n, d = X.shape
    sigma = sigma_factor * gkpca.median_distance(X)
    # Kernel rows come from the GEMM form |x|^2 + |y|^2 - 2 x.y, whose rounding is about
    # eps |x|^2: keep sigma well above that so k(x, x) is 1 to ~1e-10.
    assume(kernel == "linear" or sigma > 1e-3 * (1.0 + np.sqrt((X**2).sum(axis=1)).max()))
    est = gkpca.KernelPCADenoiser(n_components=n, sigma=sigma, kernel=kernel).fit(X)
    kmax = est.n_components_
    Y = data.draw(hnp.arrays(np.float64, (data.draw(st.integers(1, 8)), d), elements=COORD))
    for P in (X, Y):
        E = np.array([est.feature_space_error(P, n_components=j) for j in range(kmax + 1)])
        assert np.all(E >= 0)
        # default n_components means every kept axis
        np.testing.assert_array_equal(est.feature_space_error(P), E[-1])
        scale = 1.0 + np.abs(E).max()
        assert np.all(np.diff(E, axis=0) <= 1e-12 * scale), "error increased with k"
    # training poses lie in the span of the training images: error ~0 with every axis kept
    lmax = est.eigenvalues_[0] if kmax else 1.0
    assert np.all(est.feature_space_error(X) <= 1e-8 * max(1.0, lmax))


# --------------------------------------------------------------------------------------------
# (c) full rank: de-noising a training pose returns it
# --------------------------------------------------------------------------------------------
@settings(deadline=None)
@given(
    X=pose_sets(unique=True),
    sigma_factor=st.floats(0.1, 1.5),
    init=st.sampled_from(["input", "nearest"]),
)
def test_full_rank_gaussian_returns_training_poses(X, sigma_factor, init):
    n = X.shape[0]
    D = pairwise_distances(X)
    dmin = D[np.triu_indices(n, k=1)].min()
    # distinct poses, resolvable by the GEMM form |x|^2 + |y|^2 - 2 x.y of the distances
    assume(dmin > 1e-3 * (1.0 + np.abs(X).max()))
    sigma = sigma_factor * dmin
    # a well-conditioned kernel matrix: the centred one then has rank exactly N - 1
    assume(np.linalg.eigvalsh(gaussian_naive(X, X, sigma)).min() > 1e-3)
    est = gkpca.KernelPCADenoiser(n_components=n, sigma=sigma, init=init).fit(X)
    assert est.n_components_ == n - 1  # only the constant null vector is dropped
    Z, info = est.denoise(X, return_info=True)
    assert info.converged.all()
    np.testing.assert_allclose(Z, X, rtol=0, atol=1e-6)


@settings(deadline=None)
@given(X=pose_sets(), data=st.data())
def test_full_rank_linear_returns_training_poses(X, data):
    """Linear kernel at full rank: every pose of the training poses' affine hull returns."""
    n = X.shape[0]
    est = gkpca.KernelPCADenoiser(n_components=n, kernel="linear").fit(X)
    w = data.draw(hnp.arrays(np.float64, (4, n), elements=st.floats(0.01, 1.0)))
    hull = (w / w.sum(axis=1, keepdims=True)) @ X
    atol = 1e-6 * (1.0 + np.abs(X).max())
    np.testing.assert_allclose(est.denoise(X), X, rtol=0, atol=atol)
    np.testing.assert_allclose(est.denoise(hull), hull, rtol=0, atol=atol)


@pytest.mark.parametrize("kernel", ["linear", "gaussian"])
@pytest.mark.parametrize(("n", "d", "value"), [(30, 6, -7.043496608734131), (9, 1, 0.94794612)])
def test_identical_poses_keep_no_noise_axes(kernel, n, d, value):
    """Every pose alike: the centred kernel matrix is zero up to rounding, so no axis may be
    kept (a kept rounding-noise axis has a huge alpha and wrecks de-noising), and de-noising
    returns the common pose."""
    X = np.full((n, d), value)
    est = gkpca.KernelPCADenoiser(n_components=n, kernel=kernel).fit(X)
    assert est.n_components_ == 0
    rng = np.random.default_rng(0)
    np.testing.assert_allclose(est.denoise(X + 0.1 * rng.normal(size=X.shape)), X, atol=1e-9)


# --------------------------------------------------------------------------------------------
# (d) non-negative gamma: the fixed-point step is a mean shift
# --------------------------------------------------------------------------------------------
T_STEPS = 8


@settings(deadline=None)
@given(
    X=pose_sets(),
    sigma_factor=st.floats(1.0, 3.0),
    k_request=st.integers(1, 3),
    data=st.data(),
)
def test_mean_shift_objective_never_decreases(X, sigma_factor, k_request, data):
    n, d = X.shape
    sigma = sigma_factor * gkpca.median_distance(X)
    est = gkpca.KernelPCADenoiser(n_components=min(k_request, n), sigma=sigma).fit(X)
    noise = data.draw(hnp.arrays(np.float64, (n, d), elements=st.floats(-1.0, 1.0)))
    candidates = np.vstack([X.mean(axis=0), X + noise])
    G = est.expansion(candidates)
    keep = np.all(G >= 0, axis=1)
    assume(keep.any())
    Y, G = candidates[keep], G[keep]

    def objective(Z):
        return (G * gaussian_naive(Z, X, sigma)).sum(axis=1)

    f_prev = objective(Y)
    assume(np.all(f_prev > 1e-200))  # no underflow at the start
    scale = np.abs(G).sum(axis=1)
    for t in range(1, T_STEPS + 1):
        # the iteration is deterministic, so max_iter=t with tol=0 yields iterate t
        est.set_params(max_iter=t, tol=0.0)
        Z, info = est.denoise(Y, return_info=True)
        assert not info.restarted.any()
        f = objective(Z)
        assert np.all(f >= f_prev - 1e-12 * scale), f"objective decreased at step {t}"
        f_prev = f


# --------------------------------------------------------------------------------------------
# (f) thread count and eigensolver
# --------------------------------------------------------------------------------------------
def _curve(rng, n, d=6, noise=0.05):
    t = rng.uniform(0, 2 * np.pi, n)
    X = np.stack([np.sin((j % 3 + 1) * t + j) * (1 + 0.2 * j) for j in range(d)], axis=1)
    return X + noise * rng.normal(size=X.shape)


def _everything(est, X, Y):
    Z, info = est.denoise(Y, return_info=True)
    return {
        "alphas": est.alphas_,
        "eigenvalues": est.eigenvalues_,
        "sigma": np.array([est.sigma_]),
        "transform": est.transform(Y),
        "expansion": est.expansion(Y),
        "fse": est.feature_space_error(Y),
        "denoise": Z,
        **{f"info.{k}": getattr(info, k) for k in info.__dataclass_fields__},
    }


@pytest.mark.parametrize(
    ("n", "kw"),
    [
        (200, {"kernel": "gaussian", "init": "input"}),
        (200, {"kernel": "gaussian", "init": "nearest"}),
        (170, {"kernel": "linear"}),
        (700, {"kernel": "gaussian", "eigen_solver": "lanczos"}),
        (700, {"kernel": "gaussian", "eigen_solver": "block"}),
    ],
)
def test_results_do_not_depend_on_thread_count(n, kw):
    """Several 64-row kernel tiles and 128-row pre-image batches, so the threads split the work."""
    rng = np.random.default_rng(11)
    X = _curve(rng, n)
    Y = X[rng.permutation(n)[:150]] + 0.2 * rng.normal(size=(150, X.shape[1]))
    runs = {}
    for jobs in (1, 2, None):
        est = gkpca.KernelPCADenoiser(n_components=10, n_jobs=jobs, **kw).fit(X)
        runs[jobs] = _everything(est, X, Y)
    for key, ref in runs[1].items():
        for jobs in (2, None):
            assert np.array_equal(runs[jobs][key], ref), f"{key} differs with n_jobs={jobs}"


@pytest.mark.parametrize("solver", ["lanczos", "block"])
@pytest.mark.parametrize("k", [8, 16])
def test_iterative_solvers_agree_with_dense(k, solver):
    rng = np.random.default_rng(3)
    t = rng.uniform(0, 2 * np.pi, 700)
    X = np.c_[np.cos(t), np.sin(t), np.cos(2 * t), np.sin(3 * t)] + 0.05 * rng.normal(size=(700, 4))
    dense = gkpca.KernelPCADenoiser(n_components=k, eigen_solver="dense").fit(X)
    lanczos = gkpca.KernelPCADenoiser(n_components=k, eigen_solver=solver).fit(X)
    np.testing.assert_allclose(lanczos.eigenvalues_, dense.eigenvalues_, rtol=1e-8, atol=0)
    if solver == "block":  # N > 600 and 10 k < N: auto is the block solver
        auto = gkpca.KernelPCADenoiser(n_components=k).fit(X)
        for name in ("alphas_", "eigenvalues_"):
            assert np.array_equal(getattr(auto, name), getattr(lanczos, name)), name
    ev = dense.eigenvalues_
    gaps = -np.diff(ev) / ev[0]
    assert gaps.min() > 1e-4  # precondition: separated, so the axes themselves agree too
    a, b = lanczos.alphas_, dense.alphas_
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-6 * np.abs(b).max())
    Y = X[:50] + 0.1 * rng.normal(size=(50, 4))
    np.testing.assert_allclose(lanczos.denoise(Y), dense.denoise(Y), rtol=0, atol=1e-6)
