"""Figure 3 (top): noise added to the feature-space projection of clean poses, mapped back to
poses by the fixed-point pre-image."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._estimators import KernelPCADenoiser
from .._greedy import GreedyKernelPCADenoiser
from ..exceptions import InputError


# ------------------------------------------------------------------------------- pre-image
def _expansion_axes(est: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``c`` and ``A`` with ``gamma(x) = c + beta(x) A^T`` (the projection's expansion over the
    model's basis images, affine in the principal coordinates ``beta``)."""
    if isinstance(est, GreedyKernelPCADenoiser):
        return np.asarray(est.mean_coef_, dtype=float), np.asarray(est.alphas_, dtype=float)
    n = est.X_fit_.shape[0]
    a = np.asarray(est.alphas_, dtype=float)
    return np.full(n, 1.0 / n), a - a.sum(axis=0) / n


def _gauss(A: NDArray[np.float64], B: NDArray[np.float64], sigma: float) -> NDArray[np.float64]:
    d2 = (A * A).sum(1)[:, None] + (B * B).sum(1)[None, :] - 2.0 * (A @ B.T)
    return np.exp(-np.maximum(d2, 0.0) / (2.0 * sigma * sigma))


def feature_noise_preimage(
    est: KernelPCADenoiser, X: NDArray[np.float64], feature_mse: float, seed: int
) -> tuple[NDArray[np.float64], float]:
    """Corrupt the feature-space projections of clean poses ``X`` and map them back to poses.

    The principal coordinates ``beta`` of each pose get Gaussian noise ``e ~ N(0, s^2 I_k)``
    with ``k s^2 = feature_mse`` (the expected feature-space squared error, as the axes are
    orthonormal); the corrupted projection ``P Phi(x) + sum_j e_j V_j`` is mapped back to pose
    space by the fixed-point iteration started at ``x`` (the estimator's ``max_iter`` and
    tolerance; a collapsed denominator restarts once from the nearest basis pose).

    Parameters
    ----------
    est : KernelPCADenoiser or GreedyKernelPCADenoiser, fitted, Gaussian kernel
    X : ndarray of shape (n_poses, n_features)
    feature_mse : float
        Target mean of ``|e|^2``.
    seed : int

    Returns
    -------
    Z : ndarray of the shape of X
        The pre-images.
    measured : float
        The mean feature-space squared error actually added, ``dgamma^T K dgamma``.

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca import KernelPCADenoiser
    >>> t = np.linspace(0, 2 * np.pi, 80)
    >>> X = np.c_[np.cos(t), np.sin(t)]
    >>> est = KernelPCADenoiser(n_components=6, sigma=0.7).fit(X)
    >>> Z, m = feature_noise_preimage(est, X[:10], 0.0, seed=0)
    >>> bool(np.allclose(Z, est.denoise(X[:10]), atol=1e-5)), m
    (True, 0.0)
    """
    if est.kernel_params_["kernel"] not in ("gaussian", "rbf"):
        raise InputError("feature_noise_preimage needs a Gaussian-kernel model")
    B = np.asarray(est.X_fit_, dtype=float)
    sigma = float(est.sigma_)
    c, Ax = _expansion_axes(est)
    beta = est.transform(X)
    gamma = c + beta @ Ax.T
    ref = est.expansion(X)
    if not np.allclose(gamma, ref, rtol=1e-6, atol=1e-9 * max(1.0, float(np.abs(ref).max()))):
        raise RuntimeError("the model's expansion is not c + beta A^T; update _expansion_axes")
    k = Ax.shape[1]
    rng = np.random.default_rng(seed)
    e = rng.normal(0.0, np.sqrt(feature_mse / k), size=beta.shape) if feature_mse > 0 else None
    if e is not None:
        dg = e @ Ax.T
        K = _gauss(B, B, sigma)
        measured = float(np.mean(np.einsum("ij,jk,ik->i", dg, K, dg)))
        gamma = gamma + dg
    else:
        measured = 0.0
    tol = float(getattr(est, "preimage_tol", getattr(est, "tol", 1e-7)) or 0.0)
    scale = float(np.sqrt(np.mean(np.sum((B - B.mean(0)) ** 2, axis=1))))
    Z = _fixed_point(B, gamma, np.array(X, dtype=float), sigma, int(est.max_iter), tol * scale)
    return Z, measured


def _fixed_point(
    B: NDArray[np.float64],
    gamma: NDArray[np.float64],
    Z: NDArray[np.float64],
    sigma: float,
    max_iter: int,
    tol: float,
) -> NDArray[np.float64]:
    """``z <- sum_i g_i k(z, b_i) b_i / sum_i g_i k(z, b_i)`` for every row, vectorised."""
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
            if fresh.any():  # restart once from the basis pose nearest to the input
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
