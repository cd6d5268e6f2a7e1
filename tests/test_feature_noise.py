"""Figure 3 (top) of ``gkpca reproduce``: the engine's fixed point from a corrupted expansion
against the plain NumPy fixed-point loop the experiment used to run (the oracle, here)."""

from __future__ import annotations

import numpy as np
import pytest

from gkpca import GreedyKernelPCADenoiser, InputError, KernelPCADenoiser
from gkpca.experiments import feature_noise as fn


def _gauss(A: np.ndarray, B: np.ndarray, sigma: float) -> np.ndarray:
    d2 = (A * A).sum(1)[:, None] + (B * B).sum(1)[None, :] - 2.0 * (A @ B.T)
    return np.exp(-np.maximum(d2, 0.0) / (2.0 * sigma * sigma))


def _fixed_point(B, gamma, Z, sigma, max_iter, tol):
    """``z <- sum_i g_i k(z, b_i) b_i / sum_i g_i k(z, b_i)`` for every row, vectorised; a
    collapsed denominator restarts once from the basis pose nearest to the input."""
    X0 = Z.copy()
    active = np.arange(Z.shape[0])
    restarted = np.zeros(Z.shape[0], dtype=bool)
    for _ in range(max_iter):
        if active.size == 0:
            break
        K = _gauss(Z[active], B, sigma)
        W = gamma[active] * K
        den = W.sum(axis=1)
        collapsed = np.abs(den) < 1e-10 * np.abs(W).sum(axis=1)
        new = (W @ B) / np.where(collapsed, 1.0, den)[:, None]
        give_up = np.zeros(active.size, dtype=bool)
        if collapsed.any():
            where = np.flatnonzero(collapsed)
            rows = active[where]
            fresh = ~restarted[rows]
            if fresh.any():
                near = np.argmax(_gauss(X0[rows[fresh]], B, sigma), axis=1)
                Z[rows[fresh]] = B[near]
                restarted[rows[fresh]] = True
            new[where] = Z[rows]
            give_up[where[~fresh]] = True
        step = np.sqrt(np.sum((new - Z[active]) ** 2, axis=1))
        Z[active] = new
        done = ((step <= tol) & ~collapsed) | give_up
        active = active[~done]
    return Z


def _oracle(est, X, feature_mse, seed):
    B = np.asarray(est.X_fit_, dtype=float)
    sigma = float(est.sigma_)
    gamma, dg = fn._corrupted_expansion(est, X, feature_mse, seed)
    measured = 0.0
    if dg is not None:
        measured = float(np.mean(np.einsum("ij,jk,ik->i", dg, _gauss(B, B, sigma), dg)))
    tol = float(getattr(est, "preimage_tol", getattr(est, "tol", 1e-7)) or 0.0)
    scale = float(np.sqrt(np.mean(np.sum((B - B.mean(0)) ** 2, axis=1))))
    Z = _fixed_point(B, gamma, np.array(X, dtype=float), sigma, int(est.max_iter), tol * scale)
    return Z, measured


@pytest.mark.parametrize("cls", [KernelPCADenoiser, GreedyKernelPCADenoiser])
@pytest.mark.parametrize("feature_mse", [0.0, 0.3, 1.0])
def test_engine_fixed_point_from_a_corrupted_expansion_matches_the_numpy_loop(cls, feature_mse):
    t = np.linspace(0, 4 * np.pi, 160)
    X = np.c_[np.cos(t), np.sin(t), 0.4 * np.sin(2 * t), 0.1 * t]
    kw = {"random_state": 0} if cls is GreedyKernelPCADenoiser else {}
    est = cls(n_components=8, sigma=0.8, **kw).fit(X)
    Y = X[1::3] + 0.03
    Z, measured = fn.feature_noise_preimage(est, Y, feature_mse, seed=7)
    Zo, mo = _oracle(est, Y, feature_mse, seed=7)
    assert np.max(np.abs(Z - Zo)) <= 1e-10
    assert abs(measured - mo) <= 1e-10
    plain = est.denoise(Y)
    if feature_mse == 0:
        assert measured == 0.0
        np.testing.assert_allclose(Z, plain, atol=1e-6)
    else:  # the corruption moved the pre-images: the comparison is not of two identities
        assert measured == pytest.approx(feature_mse, rel=0.3)
        assert np.max(np.abs(Z - plain)) > 1e-3


def test_preimage_from_gamma_refuses_a_gamma_of_the_wrong_shape_or_with_nan():
    t = np.linspace(0, 2 * np.pi, 60)
    X = np.c_[np.cos(t), np.sin(t)]
    est = KernelPCADenoiser(n_components=4, sigma=0.7).fit(X)
    gamma = est.expansion(X[:5])
    with pytest.raises(InputError, match="gamma"):
        est._model.preimage_from_gamma(X[:5], gamma[:, 1:])
    bad = gamma.copy()
    bad[2, 3] = np.nan
    with pytest.raises(InputError, match="gamma"):
        est._model.preimage_from_gamma(X[:5], bad)
    with pytest.raises(InputError, match="init"):
        est._model.preimage_from_gamma(X[:5], gamma, init="kwok-tsang")
