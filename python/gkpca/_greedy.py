"""Greedy kernel PCA (GKPCA): a reduced training set chosen by greedy selection (Franc &
Hlavac 2003), as in Tangkuampien & Suter (2006); projecting and de-noising a pose then costs M
kernel evaluations instead of N."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._base import Integer, Options, check_array, check_n_jobs
from ._estimators import (
    DEFAULT_COMPONENTS,
    EIGEN_SOLVERS,
    KERNEL_CONSTRAINTS,
    PREIMAGE_CONSTRAINTS,
    KernelPCADenoiser,
    check_kernel,
    kernel_params,
)
from ._registry import register_estimator
from ._selection import BASES as BASES
from ._selection import SELECTION_CONSTRAINTS as SELECTION_CONSTRAINTS
from ._selection import SELECTIONS as SELECTIONS
from ._selection import GreedySelection as GreedySelection
from ._selection import _seed as _seed
from ._selection import _selection_args as _selection_args
from ._selection import _selection_kwargs as _selection_kwargs
from .exceptions import InputError


def greedy_select(
    X: ArrayLike,
    sigma: float | None = None,
    *,
    n_basis: int | None = None,
    fraction: float | None = 0.3,
    tol: float | None = None,
    tol_mean: float | None = None,
    selection: str = "greedy",
    lookahead: int = 10,
    random_state: Any = None,
    kernel: str = "gaussian",
    degree: int = 3,
    gamma: float = 1.0,
    coef0: float = 1.0,
    return_factor: bool = False,
    n_jobs: int | None = None,
) -> GreedySelection:
    """Select a reduced set of frames whose feature-space span represents all of ``X``.

    The residual ``d_i = |Phi(x_i) - P Phi(x_i)|^2`` of every frame starts at ``k(x_i, x_i)``;
    each step adds a frame and updates every residual through one new column of an incremental
    pivoted Cholesky factor (memory ``O(N M)``, never ``N x N``).

    Parameters
    ----------
    X : array_like of shape (n_frames, n_values)
    sigma : float or None
        Gaussian width; ``None``: the median distance between frames.
    n_basis : int or None
        Select at most this many frames (``1 <= n_basis <= n_frames``); overrides ``fraction``.
    fraction : float or None, default=0.3
        Select at most ``round(fraction * n_frames)`` frames, halves rounded up, at least 1
        (``0 < fraction <= 1``). With ``n_basis`` and ``fraction`` both ``None``, up to
        every frame.
    tol : float or None
        Stop once the largest residual is at most ``tol``.
    tol_mean : float or None
        Stop once the mean residual ``eps_MS`` is at most ``tol_mean``.
    selection : {"greedy", "lookahead", "rpcholesky", "uniform"}
        ``greedy``: the frame of largest residual (ties: lowest index), as in the seed;
        ``lookahead``: Franc's greedyappx score with a ``lookahead``-step lookahead;
        ``rpcholesky``: pivot sampled in proportion to the residual; ``uniform``: a random subset.
    lookahead : int, default=10
        Lookahead depth (``>= 2``) of ``selection="lookahead"``.
    random_state : int, numpy Generator or None
        Seed of the random variants.
    kernel, degree, gamma, coef0 : the kernel (see :class:`KernelPCADenoiser`).
    return_factor : bool
        Also return the N x M factor.
    n_jobs : int or None
        Threads; the result does not depend on it.

    Returns
    -------
    GreedySelection

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca import greedy_select
    >>> X = np.random.default_rng(1).normal(size=(200, 4))
    >>> s = greedy_select(X, sigma=2.0, tol_mean=1e-3, fraction=1.0)
    >>> bool(s.residual_mean[-1] <= 1e-3), s.stop
    (True, 'tol_mean')
    """
    A = check_array(X)
    kw = check_kernel(A, sigma=sigma, kernel=kernel, degree=degree, gamma=gamma, coef0=coef0)
    skw = _selection_kwargs(
        A.shape[0],
        n_basis=n_basis,
        fraction=fraction,
        tol=tol,
        tol_mean=tol_mean,
        selection=selection,
        lookahead=lookahead,
        random_state=random_state,
    )
    out = _core.greedy_select(
        A, return_factor=bool(return_factor), n_jobs=check_n_jobs(n_jobs), **kw, **skw
    )
    return GreedySelection(
        indices=out["indices"],
        residual_mean=out["residual_mean"],
        residual_max=out["residual_max"],
        residuals=out["residuals"],
        stop=str(out["stop"]),
        sigma=float(kw["sigma"]),
        factor=out.get("factor"),
    )


@register_estimator
class GreedyKernelPCADenoiser(KernelPCADenoiser):
    """Greedy kernel PCA de-noiser (GKPCA, Tangkuampien & Suter 2006): kernel PCA over a
    reduced set of training frames selected greedily, then the fixed-point pre-image.

    The seed keeps 30% of the frames. Projection and de-noising cost M kernel evaluations per
    pose (M: the number of basis frames) instead of N.

    Parameters
    ----------
    n_components : int or None, default=None
        Feature-space axes; ``None``: ``min(32, M)``. At most M.
    sigma : float or None, default=None
        Gaussian width; ``None``: the median distance between training poses.
    fraction : float or None, default=0.3
        Keep at most ``round(fraction * n_samples)`` frames; ignored when ``n_basis`` is given.
    n_basis : int or None, default=None
        Keep at most this many frames.
    tol : float or None, default=None
        Deprecated: the old name of ``selection_tol`` (it warns with a ``FutureWarning`` at
        fit). In :class:`KernelPCADenoiser` ``tol`` is the pre-image's step tolerance, here
        ``preimage_tol``.
    tol_mean : float or None, default=None
        Stop selecting once the mean residual ``eps_MS`` is at most ``tol_mean``.
    selection : {"greedy", "lookahead", "rpcholesky", "uniform"}, default="greedy"
        See :func:`greedy_select`.
    basis : {"subset", "nystrom"}, default="subset"
        ``subset``: kernel PCA of the selected frames alone (the seed). ``nystrom``: the
        principal axes of all training frames projected onto the span of the selected ones
        (Franc's greedykpca).
    random_state : int, numpy Generator or None, default=None
        Seed of the random selections.
    lookahead : int, default=10
        Depth of ``selection="lookahead"``.
    kernel, degree, gamma, coef0, max_iter, init, eigen_solver, n_jobs :
        As in :class:`KernelPCADenoiser`.
    preimage_tol : float, default=1e-7
        The pre-image step tolerance (``tol`` of :class:`KernelPCADenoiser`).
    preimage, preimage_lambda, n_neighbors, preimage_sigma, preimage_alpha :
        The pre-image, as in :class:`KernelPCADenoiser`; the learned pre-image is learned on
        the M basis frames, and Kwok–Tsang's neighbours are basis frames.
    window : int, default=1
        Temporal window, as in :class:`KernelPCADenoiser` (the basis frames are then windows).
    selection_tol : float or None, default=None
        Stop selecting once the largest feature-space residual is at most ``selection_tol``
        (``tol`` of :func:`greedy_select`).

    Attributes
    ----------
    basis_indices_ : ndarray of int64, shape (M,)
        The basis frames' indices in the training set, in selection order.
    residual_mean_, residual_max_ : ndarray of shape (M,)
        Mean and largest residual after each selection step.
    stop_ : str
        What stopped the selection (see :class:`GreedySelection`).
    X_fit_ : ndarray of shape (M, window_ * n_features_in_)
        The basis frames (the poses, or windows, the expansions run over).
    alphas_ : ndarray of shape (M, n_components_)
        The axes expressed over the basis images: ``beta = alphas_^T k_B(x) - offset``.
    mean_coef_ : ndarray of shape (M,)
        Expansion of the mean over the basis images.
    eigenvalues_, sigma_, n_components_, n_features_in_, window_, preimage_sigma_, \
    denoise_info_ :
        As in :class:`KernelPCADenoiser`.

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca import GreedyKernelPCADenoiser
    >>> t = np.linspace(0, 2 * np.pi, 300)
    >>> X = np.c_[np.cos(t), np.sin(t)]
    >>> noisy = X + np.random.default_rng(0).normal(scale=0.1, size=X.shape)
    >>> est = GreedyKernelPCADenoiser(n_components=8, sigma=0.5).fit(X)
    >>> len(est.basis_indices_), est.stop_  # a circle spans few feature-space directions
    (39, 'exhausted')
    >>> Z = est.denoise(noisy)
    >>> bool(np.mean((Z - X) ** 2) < np.mean((noisy - X) ** 2))
    True
    """

    def __init__(
        self,
        n_components: int | None = None,
        sigma: float | None = None,
        fraction: float | None = 0.3,
        n_basis: int | None = None,
        tol: float | None = None,
        tol_mean: float | None = None,
        selection: str = "greedy",
        basis: str = "subset",
        random_state: Any = None,
        lookahead: int = 10,
        kernel: str = "gaussian",
        degree: int = 3,
        gamma: float = 1.0,
        coef0: float = 1.0,
        max_iter: int = 500,
        preimage_tol: float = 1e-7,
        init: str = "input",
        eigen_solver: str = "auto",
        n_jobs: int | None = None,
        preimage: str = "fixed-point",
        preimage_lambda: float = 0.0,
        n_neighbors: int = 10,
        preimage_sigma: float | None = None,
        preimage_alpha: float = 1e-4,
        window: int = 1,
        selection_tol: float | None = None,
    ) -> None:
        self.n_components = n_components
        self.sigma = sigma
        self.fraction = fraction
        self.n_basis = n_basis
        self.tol = tol  # type: ignore[assignment]  # deprecated: selection_tol
        self.tol_mean = tol_mean
        self.selection = selection
        self.basis = basis
        self.random_state = random_state
        self.lookahead = lookahead
        self.kernel = kernel
        self.degree = degree
        self.gamma = gamma
        self.coef0 = coef0
        self.max_iter = max_iter
        self.preimage_tol = preimage_tol
        self.init = init
        self.eigen_solver = eigen_solver
        self.n_jobs = n_jobs
        self.preimage = preimage
        self.preimage_lambda = preimage_lambda
        self.n_neighbors = n_neighbors
        self.preimage_sigma = preimage_sigma
        self.preimage_alpha = preimage_alpha
        self.window = window
        self.selection_tol = selection_tol

    _parameter_constraints: dict[str, list[Any]] = {
        "n_components": [None, Integer(1, "n_samples")],
        "basis": [Options(BASES)],
        **KERNEL_CONSTRAINTS,
        **{k: v for k, v in PREIMAGE_CONSTRAINTS.items() if k != "tol"},
        "preimage_tol": PREIMAGE_CONSTRAINTS["tol"],
        "eigen_solver": [Options(EIGEN_SOLVERS)],
        **{k: v for k, v in SELECTION_CONSTRAINTS.items() if k != "tol"},
        "selection_tol": SELECTION_CONSTRAINTS["tol"],
        "tol": SELECTION_CONSTRAINTS["tol"],
        "window": [Integer(1)],
    }

    #: The name of the fixed point's step tolerance (``tol`` is the selection's, deprecated).
    _preimage_tol = "preimage_tol"

    def _selection_tol(self, checked: dict[str, Any] | None = None) -> float | None:
        """The checked ``selection_tol``, or the deprecated ``tol`` (with a
        ``FutureWarning``)."""
        p = checked if checked is not None else self._params("selection_tol", "tol")
        if p["tol"] is None:
            return p["selection_tol"]  # type: ignore[no-any-return]
        if p["selection_tol"] is not None and p["selection_tol"] != p["tol"]:
            raise InputError(
                f"{type(self).__name__} got selection_tol={self.selection_tol!r} and its old "
                f"name tol={self.tol!r}; pass selection_tol only"
            )
        warnings.warn(
            f"{type(self).__name__}(tol=...) is deprecated: the selection tolerance is "
            "selection_tol (tol is the pre-image's step tolerance in KernelPCADenoiser, "
            "preimage_tol here); tol will be removed",
            FutureWarning,
            stacklevel=4,  # the caller of fit (through the scikit-learn wrapper)
        )
        return p["tol"]  # type: ignore[no-any-return]

    def fit(self, X: ArrayLike, y: object = None) -> GreedyKernelPCADenoiser:
        """Select the basis frames among ``X`` (n_frames × n_values), or among its windows,
        and fit the axes; learn the pre-image when ``preimage="learned"``.

        ``X`` may also be a Dask array or a list of motion files (read by the workers): the
        selection then runs on the current Dask client, exact (the same picks as here), and
        the axes are fitted on the client (see :mod:`gkpca.distributed`)."""
        from . import distributed

        if distributed.is_distributed_input(X):
            return distributed.fit_greedy(self, X)  # type: ignore[no-any-return]
        A, w = self._fit_rows(X)
        n = A.shape[0]
        p = self._validate_params(n_samples=n)  # before the expensive part
        kw = kernel_params(p, A)
        p["tol"] = self._selection_tol(p)
        skw = _selection_args(p)
        model = _core.GreedyKpcaModel.fit(
            A,
            p["n_components"],
            default_components=DEFAULT_COMPONENTS,
            basis=p["basis"],
            eigen_solver=p["eigen_solver"],
            n_jobs=p["n_jobs"],
            **kw,
            **skw,
        )
        self.seed_ = int(skw["seed"])
        self._set_window(w, A.shape[1])
        self._set_model(model, kw)
        self._prepare_preimage()
        return self

    def _set_model(self, model: Any, kw: dict[str, Any]) -> None:
        self._model = model
        self.kernel_params_ = dict(kw)
        self.sigma_ = float(kw["sigma"])
        self.X_fit_ = model.x_basis
        self.alphas_ = model.alpha
        self.eigenvalues_ = model.eigenvalues
        self.mean_coef_ = model.mean_coef
        self.basis_indices_ = model.basis_indices
        self.residual_mean_ = model.residual_mean
        self.residual_max_ = model.residual_max
        self.stop_ = model.stop
        self.n_components_ = int(model.n_components)
        self.n_basis_ = int(model.n_basis)
        self.basis_ = str(model.basis)
        self.n_features_in_ = int(self.X_fit_.shape[1]) // self._fitted_window()

    def expansion(self, X: ArrayLike) -> NDArray[np.float64]:
        """Coefficients ``gamma`` (n_poses × M) of the projections over the basis images
        (in selection order): ``P Phi(x) = sum_s gamma_s Phi(X_fit_[s])``."""
        return super().expansion(X)

    # -- persistence ------------------------------------------------------------------------
    def _state_arrays(self) -> dict[str, NDArray[Any]]:
        return {
            "x_basis": self.X_fit_,
            "alpha": self.alphas_,
            "eigenvalues": self.eigenvalues_,
            "mean_coef": self.mean_coef_,
            "basis_indices": np.asarray(self.basis_indices_, dtype=np.int64),
            "residual_mean": self.residual_mean_,
            "residual_max": self.residual_max_,
            **self._preimage_arrays(),
        }

    def _state_scalars(self) -> dict[str, Any]:
        return {
            "kernel_params": self.kernel_params_,
            "basis": self.basis_,
            "stop": self.stop_,
            "seed": self.seed_,
            **self._preimage_scalars(),
        }

    def _restore(self, scalars: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> None:
        kw = dict(scalars["kernel_params"])
        model = _core.GreedyKpcaModel.from_parts(
            arrays["x_basis"],
            arrays["alpha"],
            arrays["eigenvalues"],
            arrays["mean_coef"],
            basis=str(scalars["basis"]),
            indices=np.ascontiguousarray(arrays["basis_indices"], dtype=np.int64),
            residual_mean=arrays["residual_mean"],
            residual_max=arrays["residual_max"],
            stop=str(scalars["stop"]),
            **kw,
        )
        self.seed_ = int(scalars["seed"])
        self._set_window(int(scalars.get("window", 1)), int(np.shape(arrays["x_basis"])[1]))
        self._set_model(model, kw)
        self._restore_preimage(scalars, arrays)
