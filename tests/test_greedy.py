"""Greedy reduced-set selection and the GKPCA de-noiser, against an independent NumPy
implementation of the greedy pivoted Cholesky selection and dense kernel algebra."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import gkpca
from gkpca import GreedyKernelPCADenoiser, InputError, KernelPCADenoiser, greedy_select

SELECTIONS = ("greedy", "lookahead", "rpcholesky", "uniform")


# -- independent oracles ---------------------------------------------------------------------
def gauss_kernel(A: np.ndarray, B: np.ndarray, sigma: float) -> np.ndarray:
    d2 = (A**2).sum(1)[:, None] + (B**2).sum(1)[None, :] - 2.0 * A @ B.T
    return np.exp(-np.maximum(d2, 0.0) / (2.0 * sigma**2))


def numpy_greedy(X: np.ndarray, sigma: float, m: int):
    """Plain greedy pivoted Cholesky in NumPy: the largest residual (first on ties) at each
    step. Returns indices, residual curves, final residuals, the factor, and the gap between
    the two largest residuals at every pick (to skip comparisons at round-off ties)."""
    n = X.shape[0]
    d = np.ones(n)
    G = np.zeros((n, m))
    idx: list[int] = []
    means, maxs, gaps = [], [], []
    for t in range(m):
        cand = d.copy()
        cand[idx] = -np.inf
        p = int(np.argmax(cand))
        if d[p] <= 1e-12:
            break
        top2 = np.sort(cand)[-2:] if n - len(idx) > 1 else np.array([-np.inf, cand[p]])
        gaps.append(top2[1] - top2[0])
        k = gauss_kernel(X, X[p : p + 1], sigma)[:, 0]
        g = (k - G[:, :t] @ G[p, :t]) / np.sqrt(d[p])
        g[idx] = 0.0
        g[p] = np.sqrt(d[p])
        G[:, t] = g
        d = np.maximum(d - g * g, 0.0)
        idx.append(p)
        d[idx] = 0.0
        means.append(d.mean())
        maxs.append(d.max())
    t = len(idx)
    return np.array(idx), np.array(means), np.array(maxs), d, G[:, :t], np.array(gaps)


def exact_residuals(K: np.ndarray, J) -> np.ndarray:
    """``K_ii - k_J(x_i)^T K_J^-1 k_J(x_i)`` (the seed's eq. 9 term by term)."""
    J = np.asarray(J)
    KJ = K[np.ix_(J, J)]
    KxJ = K[:, J]
    return np.diag(K) - np.einsum("ij,ji->i", KxJ, np.linalg.solve(KJ, KxJ.T))


def compare_with_oracle(X: np.ndarray, sigma: float, m: int, atol: float = 1e-10) -> int:
    """Selection order and residual curves of gkpca against the NumPy oracle, up to the first
    pick made at a round-off tie; returns the number of steps compared."""
    idx, means, maxs, res, G, gaps = numpy_greedy(X, sigma, m)
    s = greedy_select(X, sigma=sigma, n_basis=m, return_factor=True)
    # Step 0 ties exactly (every Gaussian residual is 1) and both take the lowest index.
    tie = np.flatnonzero(gaps[1:] < 1e-9) + 1
    upto = int(tie[0]) if tie.size else len(idx)
    np.testing.assert_array_equal(s.indices[:upto], idx[:upto])
    if upto == len(idx) == len(s.indices):
        np.testing.assert_allclose(s.residual_mean, means, rtol=0, atol=atol)
        np.testing.assert_allclose(s.residual_max, maxs, rtol=0, atol=atol)
        np.testing.assert_allclose(s.residuals, res, rtol=0, atol=atol)
        np.testing.assert_allclose(s.factor, G, rtol=0, atol=1e-8)
    else:
        np.testing.assert_allclose(s.residual_mean[:upto], means[:upto], rtol=0, atol=atol)
    return upto


def frames(min_n: int = 3, max_n: int = 30, max_d: int = 4):
    return st.integers(min_n, max_n).flatmap(
        lambda n: st.integers(1, max_d).flatmap(
            lambda d: arrays(
                np.float64,
                (n, d),
                elements=st.floats(-3, 3, allow_nan=False, width=64),
            )
        )
    )


# -- selection properties ----------------------------------------------------------------------
@given(X=frames(), sigma=st.floats(0.3, 3.0), seed=st.integers(0, 2**32))
@settings(max_examples=60)
def test_greedy_matches_numpy_oracle_on_random_data(X, sigma, seed):
    rng = np.random.default_rng(seed)
    X = X + 1e-3 * rng.normal(size=X.shape)  # break exact duplicates' ties
    compare_with_oracle(X, sigma, X.shape[0])


@given(
    X=frames(),
    sigma=st.floats(0.4, 2.5),
    selection=st.sampled_from(SELECTIONS),
    seed=st.integers(0, 2**40),
)
@settings(max_examples=60)
def test_selection_invariants_and_eq9(X, sigma, selection, seed):
    n = X.shape[0]
    s = greedy_select(
        X,
        sigma=sigma,
        fraction=1.0,
        tol=1e-6,
        selection=selection,
        lookahead=3,
        random_state=seed,
    )
    m = len(s.indices)
    assert m >= 1
    assert len(set(s.indices.tolist())) == m
    assert ((s.indices >= 0) & (s.indices < n)).all()
    assert (s.residuals[s.indices] == 0).all()
    assert (s.residuals >= 0).all()
    assert (np.diff(s.residual_mean) <= 0).all() and (np.diff(s.residual_max) <= 0).all()
    steps = np.arange(1, m + 1)
    bound = (n - steps) / n * s.residual_max
    assert (s.residual_mean <= bound * (1 + 1e-12) + 1e-300).all()
    K = gauss_kernel(X, X, sigma)
    for t in range(m):
        eps_ms = exact_residuals(K, s.indices[: t + 1]).mean()
        assert abs(eps_ms - s.residual_mean[t]) <= 1e-8
    # The stop is justified.
    if s.stop == "tol":
        assert s.residual_max[-1] <= 1e-6 and (s.residual_max[:-1] > 1e-6).all()
    elif s.stop == "count":
        assert m == n


@given(
    n=st.integers(4, 40),
    seed=st.integers(0, 10_000),
    selection=st.sampled_from(SELECTIONS),
    fraction=st.floats(0.01, 1.0),
    tol=st.floats(1e-4, 0.9),
)
@settings(max_examples=40)
def test_stopping_rules(n, seed, selection, fraction, tol):
    X = np.random.default_rng(seed).normal(size=(n, 3))
    full = greedy_select(X, sigma=1.0, fraction=1.0, selection=selection, random_state=seed)
    M = len(full.indices)
    f = greedy_select(X, sigma=1.0, fraction=fraction, selection=selection, random_state=seed)
    assert len(f.indices) == min(max(1, int(np.floor(fraction * n + 0.5))), M)  # halves up
    np.testing.assert_array_equal(f.indices, full.indices[: len(f.indices)])
    k = max(1, M // 2)
    b = greedy_select(
        X, sigma=1.0, n_basis=k, fraction=0.01, selection=selection, random_state=seed
    )
    assert len(b.indices) == k and b.stop == "count"  # n_basis overrides fraction
    for name, curve in (("tol", full.residual_max), ("tol_mean", full.residual_mean)):
        s = greedy_select(
            X, sigma=1.0, fraction=1.0, selection=selection, random_state=seed, **{name: tol}
        )
        hit = np.flatnonzero(curve <= tol)
        want = int(hit[0]) + 1 if hit.size else M
        assert len(s.indices) == want
        if hit.size:
            assert s.stop == name


def test_full_rank_all_frames_leaves_no_residual():
    g = np.arange(6.0)
    X = np.array([[a, b] for a in g for b in g])
    for selection in SELECTIONS:
        s = greedy_select(X, sigma=0.7, fraction=1.0, selection=selection, random_state=0)
        assert len(s.indices) == len(X)
        assert s.residuals.max() <= 1e-12 and s.residual_max[-1] <= 1e-12


def test_deterministic_and_thread_count_independent():
    X = np.random.default_rng(3).normal(size=(5000, 6))
    for selection in SELECTIONS:
        runs = [
            greedy_select(
                X,
                sigma=2.0,
                n_basis=60,
                selection=selection,
                lookahead=3,
                random_state=5,
                n_jobs=j,
                return_factor=True,
            )
            for j in (1, 2, 1)
        ]
        for r in runs[1:]:
            np.testing.assert_array_equal(r.indices, runs[0].indices)
            np.testing.assert_array_equal(r.residual_mean, runs[0].residual_mean)
            np.testing.assert_array_equal(r.factor, runs[0].factor)


def test_seeded_variants_reproduce():
    X = np.random.default_rng(0).normal(size=(200, 3))
    for selection in ("rpcholesky", "uniform"):
        a = greedy_select(X, sigma=1.0, n_basis=20, selection=selection, random_state=1)
        b = greedy_select(X, sigma=1.0, n_basis=20, selection=selection, random_state=1)
        c = greedy_select(X, sigma=1.0, n_basis=20, selection=selection, random_state=2)
        np.testing.assert_array_equal(a.indices, b.indices)
        assert not np.array_equal(a.indices, c.indices)
        np.random.seed(11)  # noqa: NPY002 (random_state=None uses the global generator)
        d = greedy_select(X, sigma=1.0, n_basis=20, selection=selection)
        np.random.seed(11)  # noqa: NPY002 (random_state=None uses the global generator)
        e = greedy_select(X, sigma=1.0, n_basis=20, selection=selection)
        np.testing.assert_array_equal(d.indices, e.indices)


def test_rpcholesky_first_pivot_follows_the_diagonal():
    X = np.array([[1.0], [2.0], [0.0], [3.0]])
    picks = np.array(
        [
            greedy_select(
                X, kernel="linear", n_basis=1, selection="rpcholesky", random_state=s
            ).indices[0]
            for s in range(3000)
        ]
    )
    p = np.array([1, 4, 0, 9]) / 14
    counts = np.bincount(picks, minlength=4)
    sd = np.sqrt(3000 * p * (1 - p))
    assert (np.abs(counts - 3000 * p) <= 5 * sd + 1e-9).all(), counts


def test_full_lookahead_minimises_the_next_mean_residual():
    # With a lookahead spanning the whole residual space, Franc's score is the exact decrease
    # of the summed residual, so every pick is the best single addition.
    X = np.random.default_rng(2).normal(size=(16, 2))
    K = gauss_kernel(X, X, 0.8)
    s = greedy_select(X, sigma=0.8, n_basis=5, selection="lookahead", lookahead=16)
    g = greedy_select(X, sigma=0.8, n_basis=5)
    assert not np.array_equal(g.indices, s.indices)
    for t in range(5):
        prev = list(s.indices[:t])
        means = {j: exact_residuals(K, prev + [j]).mean() for j in range(16) if j not in prev}
        assert s.residual_mean[t] <= min(means.values()) + 1e-10


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"fraction": 0.0}, "fraction"),
        ({"fraction": 1.5}, "fraction"),
        ({"fraction": -0.2}, "fraction"),
        ({"fraction": float("nan")}, "fraction"),
        ({"n_basis": 0}, "n_basis"),
        ({"n_basis": 11}, "n_basis"),
        ({"n_basis": 2.5}, "n_basis"),
        ({"tol": -1e-3}, "tol"),
        ({"tol_mean": -1.0}, "tol_mean"),
        ({"selection": "kmeans"}, "selection"),
        ({"selection": "lookahead", "lookahead": 1}, "lookahead"),
        ({"sigma": -1.0}, "sigma"),
        ({"random_state": -3}, "random_state"),
    ],
)
def test_bad_selection_input_is_a_value_error_naming_it(kwargs, name):
    X = np.random.default_rng(0).normal(size=(10, 2))
    with pytest.raises(ValueError, match=name):
        greedy_select(X, **kwargs)
    with pytest.raises(ValueError, match=name):
        GreedyKernelPCADenoiser(n_components=2, **kwargs).fit(X)


def test_bad_estimator_input():
    X = np.random.default_rng(0).normal(size=(20, 2))
    with pytest.raises(ValueError, match="basis"):
        GreedyKernelPCADenoiser(basis="full").fit(X)
    with pytest.raises(ValueError, match="n_components"):
        GreedyKernelPCADenoiser(n_components=7, n_basis=6).fit(X)  # more axes than frames
    with pytest.raises(ValueError, match="n_components"):
        GreedyKernelPCADenoiser(n_components=0).fit(X)
    with pytest.raises(InputError, match="non-finite"):
        GreedyKernelPCADenoiser().fit(np.array([[0.0, np.nan], [1.0, 2.0]]))
    est = GreedyKernelPCADenoiser(n_components=2).fit(X)
    with pytest.raises(ValueError, match="values per pose"):
        est.denoise(np.zeros((2, 3)))
    with pytest.raises(gkpca.NotFittedError):
        GreedyKernelPCADenoiser().denoise(X)


# -- the de-noiser -----------------------------------------------------------------------------
def test_estimator_api_and_attributes():
    X = np.random.default_rng(0).normal(size=(100, 4))
    est = GreedyKernelPCADenoiser(n_components=5, sigma=1.5, random_state=0)
    assert est.get_params()["fraction"] == 0.3
    assert "basis" in est.get_params()
    est.fit(X)
    assert est.basis_indices_.shape == (30,)
    assert est.residual_mean_.shape == est.residual_max_.shape == (30,)
    assert est.X_fit_.shape == (30, 4) and est.alphas_.shape == (30, 5)
    np.testing.assert_array_equal(est.X_fit_, X[est.basis_indices_])
    assert est.n_components_ == 5 and est.n_features_in_ == 4 and est.stop_ == "count"
    assert est.transform(X).shape == (100, 5)
    assert est.expansion(X[:7]).shape == (7, 30)
    assert (est.feature_space_error(X) >= 0).all()
    Z, info = est.denoise(X[:10], return_info=True)
    assert Z.shape == (10, 4) and info.n_iter.shape == (10,)
    assert est.score(X[:10], X[:10]) <= 0
    default = GreedyKernelPCADenoiser().fit(X)
    # min(32, M) = 30 requested; the centred 30 x 30 kernel matrix has rank 29.
    assert default.n_components_ == 29
    assert (
        repr(GreedyKernelPCADenoiser(basis="nystrom")) == "GreedyKernelPCADenoiser(basis='nystrom')"
    )


@pytest.mark.parametrize("selection", SELECTIONS)
def test_subset_equals_kpca_trained_on_the_selected_frames(selection):
    X = np.random.default_rng(4).normal(size=(120, 3))
    est = GreedyKernelPCADenoiser(
        n_components=6,
        sigma=1.2,
        fraction=0.25,
        selection=selection,
        random_state=1,
        eigen_solver="dense",
    ).fit(X)
    ref = KernelPCADenoiser(n_components=6, sigma=1.2, eigen_solver="dense").fit(
        X[est.basis_indices_]
    )
    noisy = X[:20] + 0.1
    np.testing.assert_allclose(est.transform(noisy), ref.transform(noisy), atol=1e-10)
    np.testing.assert_allclose(est.expansion(noisy), ref.expansion(noisy), atol=1e-10)
    np.testing.assert_allclose(est.denoise(noisy), ref.denoise(noisy), atol=1e-8)


def test_nystrom_with_every_frame_reproduces_kpca():
    g = np.arange(5.0)
    X = np.array([[a, 1.1 * b] for a in g for b in g])
    est = GreedyKernelPCADenoiser(
        n_components=6, sigma=0.9, fraction=1.0, basis="nystrom", eigen_solver="dense"
    ).fit(X)
    ref = KernelPCADenoiser(n_components=6, sigma=0.9, eigen_solver="dense").fit(X)
    probe = np.vstack([X, np.random.default_rng(0).normal(size=(10, 2))])
    B1, B2 = est.transform(probe), ref.transform(probe)
    signs = np.sign(np.sum(B1 * B2, axis=0))
    np.testing.assert_allclose(B1 * signs, B2, atol=1e-8)
    np.testing.assert_allclose(est.eigenvalues_, ref.eigenvalues_, rtol=1e-8)
    np.testing.assert_allclose(
        est.expansion(probe), ref.expansion(probe)[:, est.basis_indices_], atol=1e-8
    )
    np.testing.assert_allclose(est.denoise(probe), ref.denoise(probe), atol=1e-6)


@given(
    n=st.integers(8, 40),
    seed=st.integers(0, 10_000),
    sigma=st.floats(0.5, 2.0),
    fraction=st.floats(0.2, 0.8),
)
@settings(max_examples=25)
def test_nystrom_is_kpca_of_the_nystrom_kernel(n, seed, sigma, fraction):
    X = np.random.default_rng(seed).normal(size=(n, 2))
    est = GreedyKernelPCADenoiser(
        n_components=1,
        sigma=sigma,
        fraction=fraction,
        selection_tol=1e-6,
        basis="nystrom",
        eigen_solver="dense",
    ).fit(X)
    K = gauss_kernel(X, X, sigma)
    J = est.basis_indices_
    Kn = K[:, J] @ np.linalg.solve(K[np.ix_(J, J)], K[J, :])
    H = np.eye(n) - 1.0 / n
    lam, V = np.linalg.eigh(H @ Kn @ H)
    lam, V = lam[::-1], V[:, ::-1]
    assert abs(est.eigenvalues_[0] - lam[0]) <= 1e-8 * max(lam[0], 1.0)
    if lam[0] - lam[1] > 1e-4 * lam[0]:
        beta = est.transform(X)[:, 0]
        want = V[:, 0] * np.sqrt(lam[0])
        np.testing.assert_allclose(beta * np.sign(beta @ want), want, atol=1e-6)


@pytest.mark.parametrize("basis", ["subset", "nystrom"])
def test_save_load_and_pickle_round_trip(tmp_path, basis):
    X = np.random.default_rng(1).normal(size=(80, 3))
    est = GreedyKernelPCADenoiser(
        n_components=4, basis=basis, selection="rpcholesky", random_state=3
    ).fit(X)
    p = tmp_path / "m.gkpca"
    est.save(str(p))
    for back in (gkpca.load(str(p)), pickle.loads(pickle.dumps(est))):
        assert isinstance(back, GreedyKernelPCADenoiser)
        np.testing.assert_array_equal(back.basis_indices_, est.basis_indices_)
        np.testing.assert_array_equal(back.residual_mean_, est.residual_mean_)
        np.testing.assert_array_equal(back.transform(X), est.transform(X))
        np.testing.assert_array_equal(back.denoise(X[:5]), est.denoise(X[:5]))
        assert back.get_params() == est.get_params() and back.stop_ == est.stop_


def test_denoising_beats_noise_on_a_curve():
    t = np.linspace(0, 2 * np.pi, 400)
    X = np.c_[np.cos(t), np.sin(t), 0.5 * np.cos(2 * t)]
    noisy = X + np.random.default_rng(0).normal(scale=0.1, size=X.shape)
    for basis in ("subset", "nystrom"):
        est = GreedyKernelPCADenoiser(n_components=8, sigma=0.6, basis=basis).fit(X)
        Z = est.denoise(noisy)
        assert np.mean((Z - X) ** 2) < 0.5 * np.mean((noisy - X) ** 2)


# -- real motion ---------------------------------------------------------------------------------
def test_selection_order_on_real_cmu_frames(cmu_dir):
    from gkpca import mocap

    P = np.asarray(mocap.load(cmu_dir / "13_17.amc").poses)
    sigma = gkpca.median_distance(P)
    steps = compare_with_oracle(P[::2], sigma, 300, atol=1e-9)
    assert steps >= 200  # compared well past the first few picks
    s = greedy_select(P, sigma=sigma)
    n = len(P)
    assert len(s.indices) == int(np.floor(0.3 * n + 0.5))
    m = np.arange(1, len(s.indices) + 1)
    assert (s.residual_mean <= (n - m) / n * s.residual_max * (1 + 1e-12)).all()


# -- blocked selection ---------------------------------------------------------------------------
def _both(X, **kw):
    from gkpca import _core

    a = _core.greedy_select(X, return_factor=True, blocked=True, **kw)
    b = _core.greedy_select(X, return_factor=True, blocked=False, **kw)
    return a, b


def _assert_identical(a, b):
    np.testing.assert_array_equal(a["indices"], b["indices"])
    np.testing.assert_array_equal(a["factor"], b["factor"])
    np.testing.assert_array_equal(a["residuals"], b["residuals"])
    np.testing.assert_array_equal(a["residual_max"], b["residual_max"])
    np.testing.assert_array_equal(a["residual_mean"], b["residual_mean"])


def test_blocked_greedy_equals_step_by_step_on_near_ties():
    # A lattice with many exactly or nearly equal distances, duplicates and tiny jitter: the
    # residuals tie (or nearly tie) at almost every step, so any difference in rounding
    # between the blocked and the step-by-step update would change the order.
    g = np.arange(12, dtype=float)
    lattice = np.array(np.meshgrid(g, g, g[:3])).reshape(3, -1).T
    rng = np.random.default_rng(5)
    X = np.vstack([lattice, lattice[:50], lattice[:200] + 1e-9 * rng.normal(size=(200, 3))])
    for sigma, m, n_jobs in [(1.5, 300, None), (3.0, 250, 1), (0.7, 400, 3)]:
        a, b = _both(X, sigma=sigma, n_basis=m, n_jobs=n_jobs)
        _assert_identical(a, b)
    a, b = _both(X, kernel="linear", n_basis=3)
    _assert_identical(a, b)


def test_blocked_greedy_equals_step_by_step_on_real_cmu_frames(cmu_dir):
    from gkpca import mocap

    P = np.ascontiguousarray(mocap.load(cmu_dir / "13_17.amc").poses)
    sigma = gkpca.median_distance(P)
    a, b = _both(P, sigma=sigma, fraction=0.3)
    _assert_identical(a, b)
    a, b = _both(P, sigma=0.2 * sigma, n_basis=1200, tol=1e-3)
    _assert_identical(a, b)
