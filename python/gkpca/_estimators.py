"""The de-noisers: linear PCA (the baseline) and Gaussian-kernel KPCA with the fixed-point
pre-image (the seed's de-noiser)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._base import (
    BaseDenoiser,
    DenoiseInfo,
    check_array,
    check_choice,
    check_float,
    check_int,
    check_n_jobs,
    median_distance,
)

#: Components kept when ``n_components=None``: ``min(DEFAULT_COMPONENTS, n_samples)``.
DEFAULT_COMPONENTS = 32

KERNELS = ("gaussian", "rbf", "linear", "polynomial", "poly")
INITS = ("input", "nearest")
EIGEN_SOLVERS = ("auto", "dense", "lanczos", "arpack")


class _Persistent(BaseDenoiser):
    """Pickling and model files through one description: parameters, scalar attributes and
    arrays (see ``gkpca._io``)."""

    def _state_arrays(self) -> dict[str, NDArray[Any]]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _state_scalars(self) -> dict[str, Any]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _restore(self, scalars: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> None:
        raise NotImplementedError  # pragma: no cover - abstract

    def __getstate__(self) -> dict[str, Any]:
        state: dict[str, Any] = {"params": self.get_params()}
        if hasattr(self, "n_features_in_"):
            state["scalars"] = self._state_scalars()
            state["arrays"] = self._state_arrays()
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.set_params(**state["params"])
        if "arrays" in state:
            self._restore(state["scalars"], state["arrays"])

    def save(self, path: str) -> None:
        """Write the fitted model to ``path`` (gkpca model format, written atomically).

        Examples
        --------
        >>> import numpy as np, tempfile, os, gkpca
        >>> est = gkpca.PCADenoiser(n_components=1).fit(np.eye(3))
        >>> p = os.path.join(tempfile.mkdtemp(), "m.gkpca")
        >>> est.save(p)
        >>> gkpca.load(p).n_components_
        1
        """
        from ._io import save

        save(self, path)


class PCADenoiser(_Persistent):
    """Linear PCA de-noiser, the baseline: project onto the top principal axes and reconstruct.

    Parameters
    ----------
    n_components : int or None, default=None
        Number of principal axes; ``None`` means ``min(32, n_samples, n_features)``.

    Attributes
    ----------
    mean_ : ndarray of shape (n_features,)
    components_ : ndarray of shape (n_components_, n_features)
        Orthonormal axes, each with its largest-magnitude entry positive.
    explained_variance_ : ndarray of shape (n_components_,)
    n_components_ : int
    n_features_in_ : int

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca import PCADenoiser
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(100, 2)) @ rng.normal(size=(2, 6))
    >>> est = PCADenoiser(n_components=2).fit(X)
    >>> bool(np.allclose(est.denoise(X), X))
    True
    """

    def __init__(self, n_components: int | None = None) -> None:
        self.n_components = n_components

    def fit(self, X: ArrayLike, y: object = None) -> PCADenoiser:
        """Fit the principal axes on the training poses ``X`` (n_frames × n_values)."""
        A = check_array(X)
        kmax = min(A.shape)
        k = (
            min(DEFAULT_COMPONENTS, kmax)
            if self.n_components is None
            else check_int(self.n_components, "n_components", 1, kmax)
        )
        self._set_model(_core.PcaModel.fit(A, k))
        return self

    def _set_model(self, model: _core.PcaModel) -> None:
        self._model = model
        self.mean_ = model.mean
        self.components_ = model.components
        self.explained_variance_ = model.explained_variance
        self.n_components_ = int(self.components_.shape[0])
        self.n_features_in_ = int(self.mean_.shape[0])

    def transform(self, X: ArrayLike) -> NDArray[np.float64]:
        """Coordinates of the poses on the principal axes."""
        A = self._check_input(X)  # first: raises NotFittedError before _model is read
        return self._model.transform(A)

    def denoise(self, X: ArrayLike) -> NDArray[np.float64]:
        """Reconstruct the poses from their top principal coordinates (same shape as ``X``)."""
        A = self._check_input(X)  # first: raises NotFittedError before _model is read
        return self._model.denoise(A)

    def _state_arrays(self) -> dict[str, NDArray[Any]]:
        return {
            "mean": self.mean_,
            "components": self.components_,
            "explained_variance": self.explained_variance_,
        }

    def _state_scalars(self) -> dict[str, Any]:
        return {}

    def _restore(self, scalars: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> None:
        self._set_model(
            _core.PcaModel.from_parts(
                arrays["mean"], arrays["components"], arrays["explained_variance"]
            )
        )


class KernelPCADenoiser(_Persistent):
    """Kernel PCA de-noiser with the fixed-point pre-image (Mika et al. 1999), as in
    Tangkuampien & Suter (2006).

    A pose is projected onto the first ``n_components`` axes of kernel PCA in feature space,
    and the projection is mapped back to pose space by the fixed-point iteration
    ``z <- sum_i g_i k(z, x_i) x_i / sum_i g_i k(z, x_i)``.

    Parameters
    ----------
    n_components : int or None, default=None
        Feature-space axes kept; ``None`` means ``min(32, n_samples)``.
    sigma : float or None, default=None
        Gaussian width in ``k(x, y) = exp(-|x - y|^2 / (2 sigma^2))``. ``None``: the median
        Euclidean distance between training poses (over at most 2000 evenly spaced poses),
        stored in ``sigma_``.
    kernel : {"gaussian", "linear", "polynomial"}, default="gaussian"
        The linear kernel has the exact pre-image ``sum_i g_i x_i`` (it equals PCA); the
        polynomial kernel supports ``transform`` but not ``denoise``.
    degree, gamma, coef0 : polynomial kernel ``(gamma x.y + coef0)^degree``.
    max_iter : int, default=500
        Fixed-point iteration cap per pose.
    tol : float, default=1e-7
        Stop when a step is at most ``tol`` times the RMS spread of the training poses.
    init : {"input", "nearest"}, default="input"
        Start at the noisy pose or at the nearest training pose.
    eigen_solver : {"auto", "dense", "lanczos"}, default="auto"
        ``auto``: Lanczos when ``n_samples > 600`` and ``10 n_components < n_samples``.
    n_jobs : int or None, default=None
        Threads for fit and de-noise; ``None`` or -1: all cores. Results do not depend on it.

    Attributes
    ----------
    X_fit_ : ndarray of shape (n_samples, n_features)
        Training poses.
    alphas_ : ndarray of shape (n_samples, n_components_)
        Expansion of each unit-norm axis over the centred training images.
    eigenvalues_ : ndarray of shape (n_components_,)
        Eigenvalues of the centred kernel matrix (not divided by n_samples), descending;
        non-positive ones are dropped, so ``n_components_`` may be below ``n_components``.
    sigma_ : float
    n_components_ : int
    n_features_in_ : int
    denoise_info_ : DenoiseInfo
        Diagnostics of the last ``denoise`` call (set by ``denoise``).

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca import KernelPCADenoiser
    >>> t = np.linspace(0, 2 * np.pi, 200)
    >>> X = np.c_[np.cos(t), np.sin(t)]
    >>> noisy = X + np.random.default_rng(0).normal(scale=0.1, size=X.shape)
    >>> est = KernelPCADenoiser(n_components=8, sigma=0.5).fit(X)
    >>> Z = est.denoise(noisy)
    >>> bool(np.mean((Z - X) ** 2) < np.mean((noisy - X) ** 2))
    True
    """

    def __init__(
        self,
        n_components: int | None = None,
        sigma: float | None = None,
        kernel: str = "gaussian",
        degree: int = 3,
        gamma: float = 1.0,
        coef0: float = 1.0,
        max_iter: int = 500,
        tol: float = 1e-7,
        init: str = "input",
        eigen_solver: str = "auto",
        n_jobs: int | None = None,
    ) -> None:
        self.n_components = n_components
        self.sigma = sigma
        self.kernel = kernel
        self.degree = degree
        self.gamma = gamma
        self.coef0 = coef0
        self.max_iter = max_iter
        self.tol = tol
        self.init = init
        self.eigen_solver = eigen_solver
        self.n_jobs = n_jobs

    # -- parameters ---------------------------------------------------------------------
    def _kernel_kwargs(self, X: NDArray[np.float64] | None) -> dict[str, Any]:
        kernel = check_choice(self.kernel, "kernel", KERNELS)
        if self.sigma is None:
            sigma = median_distance(X) if X is not None else self.sigma_
        else:
            sigma = check_float(self.sigma, "sigma", positive=True)
        return {
            "kernel": kernel,
            "sigma": sigma,
            "degree": check_int(self.degree, "degree", 1),
            "gamma": check_float(self.gamma, "gamma", positive=True),
            "coef0": check_float(self.coef0, "coef0"),
        }

    def _preimage_kwargs(self) -> dict[str, Any]:
        return {
            "max_iter": check_int(self.max_iter, "max_iter", 1),
            "tol": check_float(self.tol, "tol"),
            "init": check_choice(self.init, "init", INITS),
            "n_jobs": check_n_jobs(self.n_jobs),
        }

    def _n_components(self, n: int) -> int:
        if self.n_components is None:
            return min(DEFAULT_COMPONENTS, n)
        return check_int(self.n_components, "n_components", 1, n)

    # -- fit ------------------------------------------------------------------------------
    def fit(self, X: ArrayLike, y: object = None) -> KernelPCADenoiser:
        """Fit kernel PCA on the training poses ``X`` (n_frames × n_values)."""
        A = check_array(X)
        k = self._n_components(A.shape[0])
        kw = self._kernel_kwargs(A)
        self._preimage_kwargs()  # validate before the expensive part
        solver = check_choice(self.eigen_solver, "eigen_solver", EIGEN_SOLVERS)
        model = _core.KernelPcaModel.fit(
            A, k, eigen_solver=solver, n_jobs=check_n_jobs(self.n_jobs), **kw
        )
        self._set_model(model, kw)
        return self

    def _set_model(self, model: _core.KernelPcaModel, kw: dict[str, Any]) -> None:
        self._model = model
        self.kernel_params_ = dict(kw)
        self.sigma_ = float(kw["sigma"])
        self.X_fit_ = model.x_train
        self.alphas_ = model.alpha
        self.eigenvalues_ = model.eigenvalues
        self.n_components_ = int(model.n_components)
        self.n_features_in_ = int(self.X_fit_.shape[1])

    # -- use ------------------------------------------------------------------------------
    def transform(self, X: ArrayLike) -> NDArray[np.float64]:
        """Coordinates ``beta`` of the poses on the feature-space axes (the seed's eq. 4)."""
        A = self._check_input(X)
        return self._model.transform(A, n_jobs=check_n_jobs(self.n_jobs))

    def expansion(self, X: ArrayLike) -> NDArray[np.float64]:
        """Coefficients ``gamma`` (n_poses × n_samples) of the projections over the training
        images: ``P Phi(x) = sum_i gamma_i Phi(x_i)``, centring term included."""
        A = self._check_input(X)
        return self._model.gamma(A, n_jobs=check_n_jobs(self.n_jobs))

    def feature_space_error(self, X: ArrayLike, n_components: int | None = None) -> NDArray[Any]:
        """``|Phi(x) - P Phi(x)|^2`` per pose, with the first ``n_components`` axes."""
        A = self._check_input(X)
        k = None if n_components is None else check_int(n_components, "n_components", 0)
        return self._model.feature_space_error(A, k, n_jobs=check_n_jobs(self.n_jobs))

    def denoise(self, X: ArrayLike, return_info: bool = False) -> Any:
        """De-noise poses: project in feature space, then the fixed-point pre-image.

        Parameters
        ----------
        X : array_like of shape (n_poses, n_features_in_)
        return_info : bool, default=False
            Also return the per-pose :class:`DenoiseInfo` (always kept in ``denoise_info_``).

        Returns
        -------
        ndarray of the shape of ``X`` (and a DenoiseInfo if ``return_info``)
        """
        A = self._check_input(X)
        Z, raw = self._model.denoise(A, **self._preimage_kwargs())
        info = DenoiseInfo(**raw)
        self.denoise_info_ = info
        return (Z, info) if return_info else Z

    # -- persistence ------------------------------------------------------------------------
    def _state_arrays(self) -> dict[str, NDArray[Any]]:
        return {
            "x_train": self.X_fit_,
            "alpha": self.alphas_,
            "eigenvalues": self.eigenvalues_,
            "col_mean": self._model.col_mean,
        }

    def _state_scalars(self) -> dict[str, Any]:
        return {"k_mean": float(self._model.k_mean), "kernel_params": self.kernel_params_}

    def _restore(self, scalars: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> None:
        kw = dict(scalars["kernel_params"])
        model = _core.KernelPcaModel.from_parts(
            arrays["x_train"],
            arrays["alpha"],
            arrays["eigenvalues"],
            arrays["col_mean"],
            float(scalars["k_mean"]),
            **kw,
        )
        self._set_model(model, kw)
