"""Figure 3 (top): noise added to the feature-space projection of clean poses, mapped back to
poses by the fixed-point pre-image."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import _core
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


def feature_noise_preimage(
    est: KernelPCADenoiser, X: NDArray[np.float64], feature_mse: float, seed: int
) -> tuple[NDArray[np.float64], float]:
    """Corrupt the feature-space projections of clean poses ``X`` and map them back to poses.

    The principal coordinates ``beta`` of each pose get Gaussian noise ``e ~ N(0, s^2 I_k)``
    with ``k s^2 = feature_mse`` (the expected feature-space squared error, as the axes are
    orthonormal); the corrupted projection ``P Phi(x) + sum_j e_j V_j`` is mapped back to pose
    space by the engine's fixed-point iteration started at ``x`` (the estimator's ``max_iter``
    and tolerance; a collapsed denominator restarts once from the nearest basis pose),
    ``gkpca::preimage::fixed_point::from_expansion``.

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
    gamma, dg = _corrupted_expansion(est, X, feature_mse, seed)
    if dg is not None:
        K = _core.gram(np.asarray(est.X_fit_, dtype=float), sigma=float(est.sigma_))
        measured = float(np.mean(np.einsum("ij,jk,ik->i", dg, K, dg)))
    else:
        measured = 0.0
    tol = float(getattr(est, "preimage_tol", getattr(est, "tol", 1e-7)) or 0.0)
    Z, _ = est._model.preimage_from_gamma(
        np.array(X, dtype=float), gamma, max_iter=int(est.max_iter), tol=tol, n_jobs=est._n_jobs()
    )
    return Z, measured


def _corrupted_expansion(
    est: KernelPCADenoiser, X: NDArray[np.float64], feature_mse: float, seed: int
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """The expansion ``gamma`` (rows of X × basis frames) of the projections of ``X`` plus the
    noise ``dgamma = e A^T`` (None when ``feature_mse`` is 0), and ``dgamma``."""
    c, Ax = _expansion_axes(est)
    beta = est.transform(X)
    gamma = c + beta @ Ax.T
    ref = est.expansion(X)
    if not np.allclose(gamma, ref, rtol=1e-6, atol=1e-9 * max(1.0, float(np.abs(ref).max()))):
        raise RuntimeError("the model's expansion is not c + beta A^T; update _expansion_axes")
    if feature_mse <= 0:
        return gamma, None
    k = Ax.shape[1]
    e = np.random.default_rng(seed).normal(0.0, np.sqrt(feature_mse / k), size=beta.shape)
    dg = e @ Ax.T
    return gamma + dg, dg
