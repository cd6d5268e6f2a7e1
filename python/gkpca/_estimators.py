"""The de-noisers: linear PCA (the baseline) and Gaussian-kernel KPCA with a choice of
pre-images (the seed's fixed point by default), both optionally over temporal windows."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core, _missing
from ._base import (
    BaseDenoiser,
    DenoiseInfo,
    Integer,
    Options,
    Real,
    Threads,
    check_array,
    check_int,
    check_params,
    median_distance,
)
from ._registry import register_estimator
from ._windows import check_length, check_window, denoise_windowed, stack_windows
from .exceptions import InputError, NumericalError

#: Components kept when ``n_components=None``: ``min(DEFAULT_COMPONENTS, n_samples)``.
DEFAULT_COMPONENTS = 32

KERNELS = ("gaussian", "rbf", "linear", "polynomial", "poly")
INITS = ("input", "nearest", "kwok-tsang")
PREIMAGES = ("fixed-point", "learned", "kwok-tsang")
EIGEN_SOLVERS = ("auto", "dense", "block", "lanczos", "arpack")

#: The kernel's parameters (shared by the kernel estimators and :func:`gkpca.greedy_select`).
KERNEL_CONSTRAINTS: dict[str, list[Any]] = {
    "kernel": [Options(KERNELS)],
    "sigma": [None, Real(positive=True)],
    "degree": [Integer(1)],
    "gamma": [Real(positive=True)],
    "coef0": [Real()],
}

#: The pre-image's parameters (``tol``: the fixed point's step tolerance).
PREIMAGE_CONSTRAINTS: dict[str, list[Any]] = {
    "max_iter": [Integer(1)],
    "tol": [Real()],
    "init": [Options(INITS)],
    "n_jobs": [Threads()],
    "preimage": [Options(PREIMAGES)],
    "preimage_lambda": [Real()],
    "n_neighbors": [Integer(1)],
    "preimage_sigma": [None, Real(positive=True)],
    "preimage_alpha": [Real(positive=True)],
}


def kernel_params(checked: dict[str, Any], X: NDArray[np.float64] | None) -> dict[str, Any]:
    """The kernel's arguments for the engine from checked values (see
    ``KERNEL_CONSTRAINTS``); ``sigma=None`` becomes the median distance between the rows of
    ``X``.

    Examples
    --------
    >>> kw = check_params(KERNEL_CONSTRAINTS, dict(kernel="rbf", sigma=2, degree=3,
    ...                                            gamma=1, coef0=1))
    >>> kernel_params(kw, None)["sigma"]
    2.0
    """
    sigma = checked["sigma"]
    if sigma is None:
        if X is None:
            raise InputError("sigma=None needs the training poses to take their median distance")
        sigma = median_distance(X)
    return {
        "kernel": checked["kernel"],
        "sigma": sigma,
        "degree": checked["degree"],
        "gamma": checked["gamma"],
        "coef0": checked["coef0"],
    }


def check_kernel(
    X: NDArray[np.float64] | None,
    *,
    sigma: Any,
    kernel: Any,
    degree: Any,
    gamma: Any,
    coef0: Any,
) -> dict[str, Any]:
    """Check the kernel's arguments and return them as the engine takes them (``sigma=None``:
    the median distance between the rows of ``X``).

    Examples
    --------
    >>> check_kernel(None, sigma=1, kernel="gaussian", degree=3, gamma=1.0, coef0=1.0)["sigma"]
    1.0
    """
    values = {"kernel": kernel, "sigma": sigma, "degree": degree, "gamma": gamma, "coef0": coef0}
    return kernel_params(check_params(KERNEL_CONSTRAINTS, values), X)


def check_finite_output(Z: NDArray[np.float64]) -> None:
    """Raise ``NumericalError`` when de-noising produced a non-finite value (a model whose
    finite values overflow, e.g. near 1e308), instead of returning it."""
    bad = ~np.isfinite(Z)
    if bad.any():
        r, c = (int(v) for v in np.argwhere(bad)[0])
        raise NumericalError(
            f"de-noising gave a non-finite value ({Z[r, c]}) at row {r}, column {c}: the "
            "model's values overflow"
        )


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
        for key in ("feature_names_in_", "_sklearn_output_config"):  # scikit-learn state
            if key in self.__dict__:
                state[key] = self.__dict__[key]
        if hasattr(self, "n_features_in_"):
            state["scalars"] = self._state_scalars()
            state["arrays"] = self._state_arrays()
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.set_params(**state["params"])
        for key in ("feature_names_in_", "_sklearn_output_config"):
            if key in state:
                self.__dict__[key] = state[key]
        if "arrays" in state:
            self._restore(state["scalars"], state["arrays"])

    # -- temporal windows ---------------------------------------------------------------------
    def _fit_rows(self, X: ArrayLike) -> tuple[NDArray[np.float64], int]:
        """The training samples: the frames of ``X``, or its windows; and the window."""
        A = check_array(X)
        w = check_window(getattr(self, "window", 1))
        check_length(A, w)
        lengths = getattr(self, "_fit_segments", None)
        if lengths is None or w == 1:
            return stack_windows(A, w), w
        # ``X`` is several motions joined end to end (the tuner's training set around a
        # held-out block): windows are taken inside each, never across a join
        parts, start = [], 0
        for n in lengths:
            if n >= w:
                parts.append(stack_windows(A[start : start + n], w))
            start += n
        if start != A.shape[0] or not parts:
            raise InputError(
                f"segments of {list(lengths)} frames do not cover X of {A.shape[0]} frames "
                f"with at least one segment of window={w} frames"
            )
        return np.concatenate(parts), w

    def _fitted_window(self) -> int:
        return int(getattr(self, "window_", 1))

    def _set_window(self, w: int, width: int) -> None:
        """Record the fitted window ``w`` for samples of ``width`` values."""
        if w < 1 or width % w:
            raise InputError(f"window={w} does not divide the model's {width} values per sample")
        self.window_ = w

    def _rows(self, X: ArrayLike, name: str = "X") -> NDArray[np.float64]:
        """Checked input as the model's samples (its windows when ``window_ > 1``)."""
        A = self._check_input(X, name)
        w = self._fitted_window()
        check_length(A, w, name)
        return stack_windows(A, w)

    def _denoise_frames(
        self,
        X: ArrayLike,
        denoise_rows: Any,
    ) -> tuple[NDArray[np.float64], list[Any]]:
        """De-noise the frames of ``X`` with ``denoise_rows`` (samples -> (samples, info)),
        window by window with the overlaps averaged when ``window_ > 1``."""
        A = self._check_input(X)
        w = self._fitted_window()
        if w == 1:
            Z, infos = denoise_rows(A)
            infos = [infos]
        else:
            Z, infos = denoise_windowed(A, w, denoise_rows)
        check_finite_output(Z)
        return Z, infos

    def _check_saved_params(self) -> None:
        """Validate the stored parameters a loaded model uses (``gkpca.load`` calls this, so
        that a malformed file fails at load, naming the parameter)."""
        if type(self)._parameter_constraints:
            self._validate_params()
            return
        if getattr(self, "n_components", None) is not None:
            check_int(self.n_components, "n_components", 1)
        check_window(getattr(self, "window", 1))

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


@register_estimator
class PCADenoiser(_Persistent):
    """Linear PCA de-noiser, the baseline: project onto the top principal axes and reconstruct.

    Parameters
    ----------
    n_components : int or None, default=None
        Number of principal axes; ``None`` means ``min(32, n_samples, n_features)``.
    window : int, default=1
        Temporal window: each sample is ``window`` consecutive frames (``window * d`` values);
        the de-noised windows are averaged where they overlap, so ``denoise`` returns exactly
        the input's frames (see :mod:`gkpca._windows`). Motions must have at least ``window``
        frames.

    Attributes
    ----------
    mean_ : ndarray of shape (window_ * n_features_in_,)
    components_ : ndarray of shape (n_components_, window_ * n_features_in_)
        Orthonormal axes, each with its largest-magnitude entry positive.
    explained_variance_ : ndarray of shape (n_components_,)
    n_components_ : int
        Axes kept: those without variance are dropped, so it may be below ``n_components``
        (constant data, with no axis at all, raise ``InputError``). With fewer samples than
        values per sample the axes come from the samples' Gram matrix (same result).
    n_features_in_ : int
        Values per frame ``d`` (what ``fit`` and ``denoise`` take), also with windows.
    window_ : int
        The window the model was fitted with.

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca import PCADenoiser
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(100, 2)) @ rng.normal(size=(2, 6))
    >>> est = PCADenoiser(n_components=2).fit(X)
    >>> bool(np.allclose(est.denoise(X), X))
    True

    Windows of 5 frames: the model sees 30 values per sample, users still pass 6 per frame.

    >>> est = PCADenoiser(n_components=4, window=5).fit(X)
    >>> est.components_.shape, est.n_features_in_, est.denoise(X).shape
    ((4, 30), 6, (100, 6))
    """

    _parameter_constraints: dict[str, list[Any]] = {
        "n_components": [None, Integer(1, "n_samples")],
        "window": [Integer(1)],
    }

    def __init__(self, n_components: int | None = None, window: int = 1) -> None:
        self.n_components = n_components
        self.window = window

    def fit(self, X: ArrayLike, y: object = None) -> PCADenoiser:
        """Fit the principal axes on the training poses ``X`` (n_frames × n_values), or on
        their windows."""
        A, w = self._fit_rows(X)
        kmax = min(A.shape)
        k = self._validate_params(n_samples=kmax)["n_components"]
        k = min(DEFAULT_COMPONENTS, kmax) if k is None else k
        model = _core.PcaModel.fit(A, k)
        self._set_window(w, A.shape[1])
        self._set_model(model)
        return self

    def _set_model(self, model: _core.PcaModel) -> None:
        self._model = model
        self.mean_ = model.mean
        self.components_ = model.components
        self.explained_variance_ = model.explained_variance
        self.n_components_ = int(self.components_.shape[0])
        self.n_features_in_ = int(self.mean_.shape[0]) // self._fitted_window()

    def transform(self, X: ArrayLike) -> NDArray[np.float64]:
        """Coordinates of the poses (of their windows, one row per window) on the axes."""
        A = self._rows(X)  # first: raises NotFittedError before _model is read
        return self._model.transform(A)

    def denoise(
        self, X: ArrayLike, robust: bool = False, parents: Any = None
    ) -> NDArray[np.float64]:
        """Reconstruct the poses from their top principal coordinates (same shape as ``X``).

        ``NaN`` marks missing values: they are filled first by masked least squares on the
        axes, and ``robust=True`` also flags and fills spikes (``docs/gaps.md``; ``parents``,
        the rig's parent of every joint, -1 for none, e.g. ``Motion.pose_parents``, sharpens
        the detector); ``denoise_info_`` (a :class:`gkpca.GapInfo`) holds the masks
        ``filled`` and ``outliers``."""
        X, gaps = _missing.estimator_fill(self, X, robust, parents=parents)
        Z, _ = self._denoise_frames(X, lambda W: (self._model.denoise(W), None))
        _missing.attach(self, None, gaps, Z.shape)
        return Z

    def _denoise_prefix(self, X: ArrayLike, n_components: int) -> NDArray[np.float64]:
        """``denoise`` with the first ``n_components`` axes only (the tuner's fast path)."""
        self._check_fitted()
        k = check_int(n_components, "n_components", 1, self.n_components_)
        C = self.components_[:k]
        mean = self.mean_

        def rows(W: NDArray[np.float64]) -> tuple[NDArray[np.float64], None]:
            return mean + ((W - mean) @ C.T) @ C, None

        Z, _ = self._denoise_frames(X, rows)
        return Z

    def _state_arrays(self) -> dict[str, NDArray[Any]]:
        return {
            "mean": self.mean_,
            "components": self.components_,
            "explained_variance": self.explained_variance_,
        }

    def _state_scalars(self) -> dict[str, Any]:
        return {"window": self._fitted_window()}

    def _restore(self, scalars: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> None:
        model = _core.PcaModel.from_parts(
            arrays["mean"], arrays["components"], arrays["explained_variance"]
        )
        self._set_window(int(scalars.get("window", 1)), int(np.shape(arrays["mean"])[0]))
        self._set_model(model)


@register_estimator
class KernelPCADenoiser(_Persistent):
    """Kernel PCA de-noiser with the fixed-point pre-image (Mika et al. 1999), as in
    Tangkuampien & Suter (2006), or another pre-image.

    A pose is projected onto the first ``n_components`` axes of kernel PCA in feature space,
    and the projection is mapped back to pose space by the pre-image ``preimage``; the default
    is the fixed-point iteration ``z <- sum_i g_i k(z, x_i) x_i / sum_i g_i k(z, x_i)``.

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
    init : {"input", "nearest", "kwok-tsang"}, default="input"
        Start of the fixed point: the noisy pose, the nearest training pose, or the
        Kwok–Tsang pre-image (with ``n_neighbors``).
    eigen_solver : {"auto", "dense", "block", "lanczos"}, default="auto"
        ``block``: thick-restart block Krylov (products with blocks of vectors as GEMMs);
        ``lanczos``: single-vector Krylov–Schur; ``auto``: block when ``n_samples > 600`` and
        ``10 n_components < n_samples``, dense otherwise.
    n_jobs : int or None, default=None
        Threads for fit and de-noise; ``None`` or -1: all cores. Results do not depend on it.
    preimage : {"fixed-point", "learned", "kwok-tsang"}, default="fixed-point"
        How the projection is mapped back to a pose:

        - ``"fixed-point"``: the iteration above, with the input-space penalty
          ``preimage_lambda |z - x|^2`` of Abrahamsen & Hansen (2011) when
          ``preimage_lambda > 0``: ``z <- (sum_i g_i k_i x_i + lambda sigma^2 x) /
          (sum_i g_i k_i + lambda sigma^2)``.
        - ``"learned"``: kernel ridge regression from the feature-space coordinates back to
          the poses (Bakir et al. 2004; what scikit-learn's ``inverse_transform`` does), learned
          at fit on the training poses with its own Gaussian width ``preimage_sigma`` and ridge
          ``preimage_alpha``; it regresses the centred poses and adds the mean back.
        - ``"kwok-tsang"``: the non-iterative pre-image of Kwok & Tsang (2004) from the
          ``n_neighbors`` training poses nearest in feature space (their feature distances turned
          into pose distances through the Gaussian's inverse; neighbours where that log is
          undefined are left out and the pose is flagged).
    preimage_lambda : float, default=0.0
        Weight ``lambda >= 0`` of the penalty ``lambda |z - x|^2`` (units ``1 / |x|^2``);
        0 is the seed's iteration, a huge value returns the noisy pose.
    n_neighbors : int, default=10
        Neighbours of ``preimage="kwok-tsang"`` and of ``init="kwok-tsang"``.
    preimage_sigma : float or None, default=None
        Gaussian width of the learned pre-image's regression on the coordinates; ``None``: twice
        the median distance between the training coordinates (stored in ``preimage_sigma_``).
    preimage_alpha : float, default=1e-4
        Ridge ``> 0`` of the learned pre-image (relative to the regression kernel's unit
        diagonal).
    window : int, default=1
        Temporal window: each sample is ``window`` consecutive frames (``window * d`` values),
        the de-noised windows are averaged where they overlap, and ``denoise`` returns exactly
        the input's frames. Motions must have at least ``window`` frames.

    Attributes
    ----------
    X_fit_ : ndarray of shape (n_samples, window_ * n_features_in_)
        Training poses (training windows when ``window_ > 1``).
    alphas_ : ndarray of shape (n_samples, n_components_)
        Expansion of each unit-norm axis over the centred training images.
    eigenvalues_ : ndarray of shape (n_components_,)
        Eigenvalues of the centred kernel matrix (not divided by n_samples), descending;
        non-positive ones are dropped, so ``n_components_`` may be below ``n_components``.
        When every training sample is the same, none is kept and ``denoise`` returns that
        sample; a fit that keeps none otherwise (one sample, e.g. ``window`` as long as the
        motion; a ``sigma`` far from the data's scale) raises ``InputError``.
    sigma_ : float
    n_components_ : int
    n_features_in_ : int
        Values per frame ``d`` (what ``fit`` and ``denoise`` take), also with windows.
    window_ : int
        The window the model was fitted with.
    preimage_sigma_ : float
        Width of the learned pre-image (set once it is learned).
    denoise_info_ : DenoiseInfo
        Diagnostics of the last ``denoise`` call (set by ``denoise``), one entry per sample
        (per window when ``window_ > 1``).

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

    The learned pre-image, and windows of three frames:

    >>> est = KernelPCADenoiser(n_components=8, sigma=0.5, preimage="learned").fit(X)
    >>> bool(np.mean((est.denoise(noisy) - X) ** 2) < np.mean((noisy - X) ** 2))
    True
    >>> est = KernelPCADenoiser(n_components=8, window=3).fit(X)
    >>> est.X_fit_.shape, est.denoise(noisy).shape
    ((198, 6), (200, 2))
    """

    _parameter_constraints: dict[str, list[Any]] = {
        "n_components": [None, Integer(1, "n_samples")],
        **KERNEL_CONSTRAINTS,
        **PREIMAGE_CONSTRAINTS,
        "eigen_solver": [Options(EIGEN_SOLVERS)],
        "window": [Integer(1)],
    }

    #: The name of the fixed point's step tolerance.
    _preimage_tol = "tol"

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
        preimage: str = "fixed-point",
        preimage_lambda: float = 0.0,
        n_neighbors: int = 10,
        preimage_sigma: float | None = None,
        preimage_alpha: float = 1e-4,
        window: int = 1,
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
        self.preimage = preimage
        self.preimage_lambda = preimage_lambda
        self.n_neighbors = n_neighbors
        self.preimage_sigma = preimage_sigma
        self.preimage_alpha = preimage_alpha
        self.window = window

    # -- parameters ---------------------------------------------------------------------
    def _kernel_kwargs(self, X: NDArray[np.float64] | None) -> dict[str, Any]:
        """The kernel's arguments for the engine (``X``: the training samples, for
        ``sigma=None``; None: the fitted ``sigma_``)."""
        checked = self._params("kernel", "sigma", "degree", "gamma", "coef0")
        if checked["sigma"] is None and X is None:
            checked["sigma"] = self.sigma_
        return kernel_params(checked, X)

    def _preimage_kwargs(self) -> dict[str, Any]:
        """The fixed point's arguments (checked at fit; again only after ``set_params``)."""
        tol = self._preimage_tol
        p = self._params("max_iter", tol, "init", "n_jobs")
        return {"max_iter": p["max_iter"], "tol": p[tol], "init": p["init"], "n_jobs": p["n_jobs"]}

    def _method_kwargs(self) -> dict[str, Any]:
        """The checked pre-image choice and its parameters."""
        p = self._params("preimage", "preimage_lambda", "n_neighbors")
        return {
            "preimage": p["preimage"],
            "lam": p["preimage_lambda"],
            "n_neighbors": p["n_neighbors"],
        }

    def _learned_key(self) -> tuple[float | None, float]:
        p = self._params("preimage_sigma", "preimage_alpha")
        return p["preimage_sigma"], p["preimage_alpha"]

    def _n_jobs(self) -> int | None:
        return self._params("n_jobs")["n_jobs"]  # type: ignore[no-any-return]

    def _preimage_cache(self) -> dict[str, Any]:
        """Pre-image state derived from the current model (reset when the model changes)."""
        cache: dict[str, Any] | None = getattr(self, "_pcache", None)
        if cache is None or cache.get("model") is not self._model:
            cache = {"model": self._model}
            self._pcache = cache
        return cache

    def _coordinates(self, k: int | None = None) -> Any:
        """The basis frames' coordinates on ``k`` axes (None: all; for the Kwok–Tsang
        pre-image and the learned one), computed once per model."""
        cache = self._preimage_cache()
        key = ("coords", k)
        if key not in cache:
            cache[key] = self._model.basis_coordinates(k, n_jobs=self._n_jobs())
        return cache[key]

    def _learned(self, k: int | None = None) -> Any:
        """The learned pre-image on ``k`` axes (None: all) for the current
        ``preimage_sigma``/``preimage_alpha``, learned on the basis frames when missing or
        when those changed since."""
        key = ("learned", k, self._learned_key())
        cache = self._preimage_cache()
        if key not in cache:
            for old in [c for c in cache if c[0] == "learned" and c[1] == k]:
                del cache[old]
            sigma, alpha = key[2]
            cache[key] = self._model.learn_preimage(
                sigma=sigma,
                alpha=alpha,
                n_components=k,
                coords=self._coordinates(k),
                n_jobs=self._n_jobs(),
            )
        learned = cache[key]
        if k is None:
            self.preimage_sigma_ = float(learned.sigma)
        return learned

    def _denoise_samples(
        self, A: NDArray[np.float64], k: int | None = None
    ) -> tuple[NDArray[np.float64], Any]:
        """De-noise samples of the model's width with the chosen pre-image, ``k`` axes."""
        kw = self._preimage_kwargs()
        mk = self._method_kwargs()
        if mk["preimage"] == "fixed-point" and mk["lam"] == 0.0 and kw["init"] != "kwok-tsang":
            return self._model.denoise(A, n_components=k, **kw)  # the seed's iteration
        extra: dict[str, Any] = {}
        if mk["preimage"] == "learned":
            extra["learned"] = self._learned(k)
        if mk["preimage"] == "kwok-tsang" or (
            mk["preimage"] == "fixed-point" and kw["init"] == "kwok-tsang"
        ):
            extra["coords"] = self._coordinates(k)
        return self._model.denoise_with(A, n_components=k, **mk, **kw, **extra)

    def _denoise_prefix(self, X: ArrayLike, n_components: int) -> NDArray[np.float64]:
        """``denoise`` with the first ``n_components`` axes only (the tuner's fast path: one
        fit serves every smaller ``n_components``)."""
        self._check_fitted()
        k = check_int(n_components, "n_components", 1, self.n_components_)
        Z, _ = self._denoise_frames(X, lambda W: self._denoise_samples(W, k))
        return Z

    def _prepare_preimage(self) -> None:
        """Validate the pre-image parameters at fit, and learn the learned pre-image."""
        mk = self._method_kwargs()
        if mk["preimage"] == "learned":
            self._learned()
        else:
            self._learned_key()

    def _preimage_arrays(self) -> dict[str, NDArray[Any]]:
        if self.preimage != "learned":
            return {}
        learned = self._learned()
        return {
            "preimage_beta": learned.beta,
            "preimage_coef": learned.coef,
            "preimage_mean": learned.mean,
        }

    def _preimage_scalars(self) -> dict[str, Any]:
        out: dict[str, Any] = {"window": self._fitted_window()}
        if self.preimage == "learned":
            learned = self._learned()
            out["preimage_sigma"] = float(learned.sigma)
            out["preimage_alpha"] = float(learned.alpha)
        return out

    def _restore_preimage(self, scalars: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> None:
        if "preimage_coef" not in arrays:
            return
        learned = _core.LearnedPreimageModel.from_parts(
            np.ascontiguousarray(arrays["preimage_beta"]),
            np.ascontiguousarray(arrays["preimage_coef"]),
            np.ascontiguousarray(arrays["preimage_mean"]),
            float(scalars["preimage_sigma"]),
            float(scalars["preimage_alpha"]),
        )
        self._preimage_cache()[("learned", None, self._learned_key())] = learned
        self.preimage_sigma_ = float(learned.sigma)

    # -- fit ------------------------------------------------------------------------------
    def fit(self, X: ArrayLike, y: object = None) -> KernelPCADenoiser:
        """Fit kernel PCA on the training poses ``X`` (n_frames × n_values), or on their
        windows; learn the pre-image when ``preimage="learned"``."""
        A, w = self._fit_rows(X)
        p = self._validate_params(n_samples=A.shape[0])  # before the expensive part
        k = min(DEFAULT_COMPONENTS, A.shape[0]) if p["n_components"] is None else p["n_components"]
        kw = kernel_params(p, A)
        model = _core.KernelPcaModel.fit(
            A, k, eigen_solver=p["eigen_solver"], n_jobs=p["n_jobs"], **kw
        )
        self._set_window(w, A.shape[1])
        self._set_model(model, kw)
        self._prepare_preimage()
        return self

    def _set_model(self, model: _core.KernelPcaModel, kw: dict[str, Any]) -> None:
        self._model = model
        self.kernel_params_ = dict(kw)
        self.sigma_ = float(kw["sigma"])
        self.X_fit_ = model.x_train
        self.alphas_ = model.alpha
        self.eigenvalues_ = model.eigenvalues
        self.n_components_ = int(model.n_components)
        self.n_features_in_ = int(self.X_fit_.shape[1]) // self._fitted_window()

    # -- use ------------------------------------------------------------------------------
    def transform(self, X: ArrayLike) -> NDArray[np.float64]:
        """Coordinates ``beta`` of the poses on the feature-space axes (the seed's eq. 4);
        one row per window when ``window_ > 1``."""
        A = self._rows(X)
        return self._model.transform(A, n_jobs=self._n_jobs())

    def expansion(self, X: ArrayLike) -> NDArray[np.float64]:
        """Coefficients ``gamma`` (n_poses × n_samples) of the projections over the training
        images: ``P Phi(x) = sum_i gamma_i Phi(x_i)``, centring term included (one row per
        window when ``window_ > 1``)."""
        A = self._rows(X)
        return self._model.gamma(A, n_jobs=self._n_jobs())

    def feature_space_error(self, X: ArrayLike, n_components: int | None = None) -> NDArray[Any]:
        """``|Phi(x) - P Phi(x)|^2`` per pose (per window when ``window_ > 1``), with the
        first ``n_components`` axes."""
        A = self._rows(X)
        k = None if n_components is None else check_int(n_components, "n_components", 0)
        return self._model.feature_space_error(A, k, n_jobs=self._n_jobs())

    def denoise(
        self, X: ArrayLike, return_info: bool = False, robust: bool = False, parents: Any = None
    ) -> Any:
        """De-noise poses: project in feature space, then the pre-image ``preimage``.

        ``NaN`` marks missing values: they are filled first from the learned motion (masked
        kernel, weighted pre-image, joined to the motion across each gap), and
        ``robust=True`` also flags and fills spikes (``docs/gaps.md``); ``denoise_info_``
        then also holds the masks ``filled`` and ``outliers`` (frames x values).

        With ``window_ > 1`` every window of consecutive frames is de-noised and each frame
        is the mean of its de-noised copies; the diagnostics are then per window.

        Parameters
        ----------
        X : array_like of shape (n_poses, n_features_in_)
        return_info : bool, default=False
            Also return the per-pose :class:`DenoiseInfo` (always kept in ``denoise_info_``).
        robust : bool, default=False
            Also flag and fill spikes.
        parents : sequence of int, optional
            The rig's parent of every joint (3-value block), -1 for none, e.g.
            ``Motion.pose_parents``: the spike detector then tells a lone spike from a turn
            of the body by the joints a turn would move with it.

        Returns
        -------
        ndarray of the shape of ``X`` (and a DenoiseInfo if ``return_info``)
        """
        X, gaps = _missing.estimator_fill(self, X, robust, parents=parents)
        Z, raws = self._denoise_frames(X, self._denoise_samples)
        info = DenoiseInfo(**{key: np.concatenate([r[key] for r in raws]) for key in raws[0]})
        info = _missing.attach(self, info, gaps, Z.shape)
        return (Z, info) if return_info else Z

    # -- persistence ------------------------------------------------------------------------
    def _state_arrays(self) -> dict[str, NDArray[Any]]:
        return {
            "x_train": self.X_fit_,
            "alpha": self.alphas_,
            "eigenvalues": self.eigenvalues_,
            "col_mean": self._model.col_mean,
            **self._preimage_arrays(),
        }

    def _state_scalars(self) -> dict[str, Any]:
        return {
            "k_mean": float(self._model.k_mean),
            "kernel_params": self.kernel_params_,
            **self._preimage_scalars(),
        }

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
        self._set_window(int(scalars.get("window", 1)), int(np.shape(arrays["x_train"])[1]))
        self._set_model(model, kw)
        self._restore_preimage(scalars, arrays)
