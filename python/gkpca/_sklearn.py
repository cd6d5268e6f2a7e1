"""scikit-learn integration of the de-noisers, without a scikit-learn dependency.

:class:`SklearnMixin` (a base of every de-noiser) adds what scikit-learn's pipelines, model
selection and ``check_estimator`` expect of a transformer:

- ``transform`` gives feature-space (or principal) coordinates and ``inverse_transform`` maps
  them back to poses so that ``inverse_transform(transform(X)) == denoise(X)`` exactly, as
  with scikit-learn's ``KernelPCA``: ``Pipeline([StandardScaler(), denoiser])`` de-noises end
  to end with ``pipe.inverse_transform(pipe.transform(X))``. PCA maps any coordinates back.
  The fixed-point pre-image starts at the noisy pose, which the coordinates do not hold, so
  the kernel de-noisers remember the input of their last ``transform`` (a reference, not a
  copy) and de-noise it when given that call's output; other coordinates need
  ``preimage="learned"`` (a map from coordinates to poses) or raise a clear error.
- ``fit_transform``, ``get_feature_names_out`` (one name per output coordinate,
  ``kernelpcadenoiser0`` ...), ``feature_names_in_`` (the columns of a DataFrame given to
  ``fit``; ``denoise`` and ``inverse_transform`` label their poses with them),
  ``set_output(transform="pandas" | "polars" | "default")``, ``__sklearn_tags__``
  (scikit-learn >= 1.6 asks for it; scikit-learn is imported only when it calls) and
  ``__sklearn_is_fitted__``.
- ``score(X_noisy, X_clean)`` needs the clean poses. ``GridSearchCV(est, grid).fit(X)`` has
  none; scikit-learn turns a failing ``score`` into a NaN and a warning and then picks the
  first setting, so when scikit-learn's passthrough scorer calls ``score`` without
  ``X_clean`` it gets a value that is not a number and scikit-learn raises ``ValueError`` with
  this module's explanation. Grid-search with :func:`make_denoise_scorer` instead (noise
  added to each held-out fold of the clean training motion) or :func:`gkpca.tune`.

Examples
--------
>>> import numpy as np, gkpca
>>> X = np.random.default_rng(0).normal(size=(40, 3))
>>> est = gkpca.KernelPCADenoiser(n_components=4).fit(X)
>>> bool(np.array_equal(est.inverse_transform(est.transform(X)), est.denoise(X)))
True
>>> list(est.get_feature_names_out())
['kernelpcadenoiser0', 'kernelpcadenoiser1', 'kernelpcadenoiser2', 'kernelpcadenoiser3']
"""

from __future__ import annotations

import functools
import sys
import threading
import weakref
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import check_array, check_not_sparse, mean_squared_error
from .exceptions import InputError

__all__ = ["SklearnMixin", "make_denoise_scorer", "check_not_sparse"]

_OUTPUTS = ("default", "pandas", "polars")
_local = threading.local()
#: estimator -> (output, input) of its last ``transform`` (kept outside the estimator's
#: ``__dict__``: scikit-learn requires ``transform`` to leave that unchanged)
_LAST_TRANSFORM: weakref.WeakKeyDictionary[Any, tuple[Any, Any]] = weakref.WeakKeyDictionary()

NO_TARGET_MESSAGE = (
    "score(X_noisy, X_clean) needs the clean poses X_clean, and {name} got none: "
    "GridSearchCV(...).fit(X) without a clean target cannot score a de-noiser. Pass "
    "scoring=gkpca.make_denoise_scorer(noise_std) (it adds noise to each held-out fold of "
    "the clean motion and scores against it), use gkpca.tune(est, X, noise_std), or fit the "
    "search on (X_noisy, X_clean)"
)


PIPELINE_MESSAGE = (
    "{name}.score(X_noisy, X_clean) called by a Pipeline: the Pipeline passes X_clean on "
    "without its scaling steps, so the score would compare poses in different units. Score a "
    "pipeline with scoring=gkpca.make_denoise_scorer(noise_std), or call score on the "
    "de-noiser with scaled clean poses"
)


def _check_enough_samples(est: Any, X: Any) -> None:
    """(Kernel) PCA of one sample has no axis: refuse it by name before the engine would."""
    shape = getattr(X, "shape", None)
    window = getattr(est, "window", 1)
    if shape is None or len(shape) != 2 or not isinstance(window, int) or window < 1:
        return  # fit's own validation reports these
    n = int(shape[0]) - window + 1
    if n == 1:
        what = "1 pose" if window == 1 else f"1 window of {window} frames from {shape[0]} frames"
        raise InputError(
            f"X gives {what}: n_samples = 1 (shape {tuple(shape)}), but "
            f"{'kernel PCA' if hasattr(est, 'kernel') else 'PCA'} needs at least 2 samples"
        )


def _same_shape_2d(y: Any, X: Any) -> bool:
    try:
        return bool(np.asarray(y).ndim == 2 and np.asarray(y).shape == np.asarray(X).shape)
    except Exception:  # not array-like: not a target of poses
        return False


def _feature_names(X: Any) -> NDArray[Any] | None:
    """The string column names of a DataFrame (pandas, polars, ...), else None."""
    cols = getattr(X, "columns", None)
    if cols is None or not hasattr(X, "shape"):
        return None
    names = [c for c in cols]
    if len(names) == 0 or not all(isinstance(c, str) for c in names):
        return None
    return np.asarray(names, dtype=object)


def _global_output() -> str:
    sk = sys.modules.get("sklearn")
    if sk is None:
        return "default"
    try:
        return str(sk.get_config().get("transform_output", "default"))
    except Exception:  # pragma: no cover - an unusual scikit-learn
        return "default"


def _wrap_output(Z: Any, how: str, columns: Any, index: Any = None) -> Any:
    if how == "default" or not isinstance(Z, np.ndarray) or Z.ndim != 2:
        return Z
    cols = list(columns) if columns is not None else [f"x{j}" for j in range(Z.shape[1])]
    if how == "pandas":
        import pandas as pd

        if index is not None and len(index) != len(Z):
            index = None
        return pd.DataFrame(Z, columns=cols, index=index, copy=False)
    import polars as pl

    return pl.DataFrame(Z, schema=cols, orient="row")


class _Depth:
    """Re-entrancy guard: only the outermost wrapped call checks names and wraps output
    (a subclass's ``fit`` calling ``super().fit`` is one call)."""

    def __init__(self) -> None:
        self.n = 0


def _depth() -> _Depth:
    d = getattr(_local, "depth", None)
    if d is None:
        d = _local.depth = _Depth()
    return d


def _outermost(method: Any, kind: str) -> Any:
    @functools.wraps(method)
    def wrapper(self: Any, X: Any = None, *args: Any, **kwargs: Any) -> Any:
        d = _depth()
        if d.n:
            return method(self, X, *args, **kwargs)
        d.n += 1
        try:
            return getattr(self, f"_sk_{kind}")(method, X, *args, **kwargs)
        finally:
            d.n -= 1

    wrapper.__wrapped_kind__ = kind  # type: ignore[attr-defined]
    return wrapper


_WRAPPED = {"fit": "fit", "transform": "transform", "denoise": "denoise"}


class SklearnMixin:
    """scikit-learn transformer protocol for the de-noisers (see the module docstring)."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        for name, kind in _WRAPPED.items():
            fn = cls.__dict__.get(name)
            if fn is not None and not hasattr(fn, "__wrapped_kind__"):
                setattr(cls, name, _outermost(fn, kind))

    # -- wrapped calls ---------------------------------------------------------------------
    def _sk_fit(self, method: Any, X: Any, y: Any = None, *args: Any, **kwargs: Any) -> Any:
        check_not_sparse(X)
        if y is not None and _same_shape_2d(y, X):
            # fit(X_noisy, X_clean): a de-noiser learns from the clean poses (so that
            # GridSearchCV(est, grid).fit(X_noisy, X_clean) trains on clean folds and scores
            # with score(X_noisy, X_clean)); other targets are ignored, as by transformers
            X = y
        _check_enough_samples(self, X)
        names = _feature_names(X)
        out = method(self, X, y, *args, **kwargs)
        if names is not None:
            self.feature_names_in_ = names
        elif "feature_names_in_" in self.__dict__:
            del self.feature_names_in_
        _LAST_TRANSFORM.pop(self, None)
        return out

    def _check_names(self, X: Any) -> None:
        check_not_sparse(X)
        fitted = self.__dict__.get("feature_names_in_")
        names = _feature_names(X)
        if fitted is None or names is None:
            return
        if len(names) != len(fitted) or not np.all(names == fitted):
            raise InputError(
                "The feature names should match those that were passed during fit: "
                f"got {list(names)[:5]}..., fitted with {list(fitted)[:5]}..."
            )

    def _sk_transform(self, method: Any, X: Any, *args: Any, **kwargs: Any) -> Any:
        self._check_names(X)
        Y = method(self, X, *args, **kwargs)
        if isinstance(Y, np.ndarray):
            # the fixed point starts at the input pose: remember it for inverse_transform
            _LAST_TRANSFORM[self] = (Y, X)
        return self._output(Y, self.get_feature_names_out(), getattr(X, "index", None))

    def _sk_denoise(self, method: Any, X: Any, *args: Any, **kwargs: Any) -> Any:
        self._check_names(X)
        out = method(self, X, *args, **kwargs)
        n_iter = getattr(self.__dict__.get("denoise_info_"), "n_iter", None)
        if n_iter is not None:  # the fixed point's iterations (max over poses) of this call
            self.n_iter_ = int(np.max(n_iter)) if np.size(n_iter) else 0
        index = getattr(X, "index", None)
        if isinstance(out, tuple):
            return (self._output(out[0], self._pose_names(), index), *out[1:])
        return self._output(out, self._pose_names(), index)

    # -- output ------------------------------------------------------------------------------
    def set_output(self, *, transform: str | None = None) -> Any:
        """Container of ``transform``, ``fit_transform``, ``inverse_transform`` and
        ``denoise`` results: ``"default"`` (NumPy), ``"pandas"``, ``"polars"``, or ``None``
        (unchanged); as scikit-learn's ``set_output``.

        Examples
        --------
        >>> from gkpca import PCADenoiser
        >>> PCADenoiser().set_output(transform="default").__class__.__name__
        'PCADenoiser'
        """
        if transform is None:
            return self
        if transform not in _OUTPUTS:
            raise InputError(
                f"set_output(transform=...) must be one of {_OUTPUTS}, got {transform!r}"
            )
        self._sklearn_output_config = {"transform": transform}
        return self

    def _output(self, Z: Any, columns: Any, index: Any = None) -> Any:
        cfg = self.__dict__.get("_sklearn_output_config", {}).get("transform", "default")
        how = (
            _global_output()
            if cfg == "default" and "_sklearn_output_config" not in self.__dict__
            else cfg
        )
        return _wrap_output(Z, how, columns, index)

    def _pose_names(self) -> Any:
        names = self.__dict__.get("feature_names_in_")
        if names is not None:
            return names
        return [f"x{j}" for j in range(int(self.n_features_in_))]

    # -- the transformer protocol --------------------------------------------------------
    def fit_transform(self, X: ArrayLike, y: object = None, **fit_params: Any) -> Any:
        """``fit(X, y).transform(X)``."""
        return self.fit(X, y, **fit_params).transform(X)  # type: ignore[attr-defined]

    def get_feature_names_out(self, input_features: Any = None) -> NDArray[Any]:
        """Names of the ``transform`` outputs: ``<classname><i>`` per coordinate, as
        scikit-learn's ``KernelPCA``/``PCA`` (with windows, one row per window).

        ``input_features`` is checked against ``feature_names_in_`` when given.
        """
        self._check_fitted()  # type: ignore[attr-defined]
        if input_features is not None:
            given = np.asarray(input_features, dtype=object)
            fitted = self.__dict__.get("feature_names_in_")
            if fitted is not None and (len(given) != len(fitted) or np.any(given != fitted)):
                raise InputError("input_features is not equal to feature_names_in_")
            if fitted is None and len(given) != self.n_features_in_:  # type: ignore[attr-defined]
                raise InputError(
                    "input_features should have length equal to number of features "
                    f"({self.n_features_in_}), got {len(given)}"  # type: ignore[attr-defined]
                )
        prefix = type(self).__name__.lower()
        return np.asarray([f"{prefix}{i}" for i in range(self._n_outputs())], dtype=object)

    def _n_outputs(self) -> int:
        return int(self.n_components_)  # type: ignore[attr-defined]

    def inverse_transform(self, X: ArrayLike) -> Any:
        """Poses from ``transform`` coordinates: ``inverse_transform(transform(X))`` equals
        ``denoise(X)``.

        PCA reconstructs any coordinates (windows: overlaps averaged). The kernel de-noisers
        de-noise the input of their last ``transform`` when given its output; other
        coordinates go through the learned pre-image (``preimage="learned"``), or raise
        ``InputError``.
        """
        self._check_fitted()  # type: ignore[attr-defined]
        check_not_sparse(X)
        Y = np.asarray(X)
        last = _LAST_TRANSFORM.get(self)
        if last is not None and (
            Y is last[0] or (Y.shape == last[0].shape and np.array_equal(Y, last[0]))
        ):
            d = _depth()
            d.n += 1
            try:
                Z = self.denoise(last[1])  # type: ignore[attr-defined]
            finally:
                d.n -= 1
            index = getattr(last[1], "index", None)
        else:
            Z = self._inverse_coordinates(self._check_coordinates(Y))
            index = getattr(X, "index", None)
        return self._output(Z, self._pose_names(), index)

    def _check_coordinates(self, Y: NDArray[Any]) -> NDArray[np.float64]:
        A = check_array(Y, "X")
        k = self._n_outputs()
        if A.shape[1] != k:
            raise InputError(
                f"X has {A.shape[1]} features, but inverse_transform of "
                f"{type(self).__name__} is expecting {k} features as input (coordinates)"
            )
        return A

    def _inverse_coordinates(self, Y: NDArray[np.float64]) -> NDArray[np.float64]:
        if hasattr(self, "components_") and not hasattr(self, "alphas_"):  # linear PCA
            W = self.mean_ + Y @ self.components_  # type: ignore[attr-defined]
            return _average_windows(W, int(getattr(self, "window_", 1)))
        if getattr(self, "preimage", None) == "learned":
            k = Y.shape[1]
            learned = self._learned(None if k == self.n_components_ else k)  # type: ignore[attr-defined]
            return _average_windows(learned.predict(Y), int(getattr(self, "window_", 1)))
        pre = getattr(self, "preimage", None)
        raise InputError(
            f"inverse_transform of {type(self).__name__} with preimage={pre!r} "
            "needs the poses the coordinates came from (the fixed point starts at the noisy "
            "pose): pass the output of this estimator's last transform, call denoise(X), or "
            "use preimage='learned'"
        )

    # -- scikit-learn hooks --------------------------------------------------------------
    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "n_features_in_")

    def __sklearn_tags__(self) -> Any:
        """Estimator tags for scikit-learn >= 1.6: a transformer taking dense float input,
        no target required, NaN refused. Only scikit-learn calls this, so importing it here
        keeps it an optional dependency."""
        from sklearn.utils import InputTags, Tags, TargetTags, TransformerTags

        return Tags(
            estimator_type=None,
            target_tags=TargetTags(required=False),
            transformer_tags=TransformerTags(preserves_dtype=["float64"]),
            input_tags=InputTags(two_d_array=True, sparse=False, allow_nan=False),
            requires_fit=True,
            non_deterministic=False,
        )

    def _no_target(self) -> Any:
        """What ``score`` does without ``X_clean``: raise, or, when scikit-learn's passthrough
        scorer is the caller, return a non-number that makes scikit-learn raise (its scoring
        errors would otherwise become NaN scores and a silently chosen first setting)."""
        return _refuse(NO_TARGET_MESSAGE.format(name=type(self).__name__), sys._getframe(2))

    def _refuse_pipeline_target(self) -> Any:
        """``Pipeline.score(X_noisy, X_clean)`` transforms ``X_noisy`` through the steps
        before the de-noiser but passes ``X_clean`` on unscaled: refuse that comparison."""
        frame = sys._getframe(2)
        if frame is not None and frame.f_globals.get("__name__", "") == "sklearn.pipeline":
            return _refuse(PIPELINE_MESSAGE.format(name=type(self).__name__), frame)
        return None


def _average_windows(W: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    """Frames from ``n - w + 1`` flattened windows: each frame is the mean of its copies."""
    if window == 1:
        return np.ascontiguousarray(W)
    from ._windows import window_counts

    m, wd = W.shape
    d = wd // window
    n = m + window - 1
    out = np.zeros((n, d))
    parts = W.reshape(m, window, d)
    for j in range(window):
        out[j : j + m] += parts[:, j]
    return out / window_counts(n, window)[:, None]


def _refuse(message: str, frame: Any) -> Any:
    for _ in range(4):  # the scorer, or the scorer through Pipeline.score
        if frame is None:
            break
        if frame.f_globals.get("__name__", "") == "sklearn.metrics._scorer":
            return _NoTarget(message)
        frame = frame.f_back
    raise InputError(message)


class _NoTarget:
    """Not a number: scikit-learn raises ``ValueError("scoring must return a number, got
    <this> ...")``, and this prints as the explanation."""

    def __init__(self, message: str) -> None:
        self.message = message

    def __repr__(self) -> str:
        return self.message

    __str__ = __repr__


def make_denoise_scorer(noise_std: float | ArrayLike, random_state: int = 0) -> Any:
    """A scikit-learn scorer for de-noisers fitted on clean motion: it adds Gaussian noise of
    ``noise_std`` (a number, or one per value) to each held-out fold, de-noises it and returns
    the negative mean squared pose error against the fold.

    Use it as ``GridSearchCV(est, grid, scoring=make_denoise_scorer(0.5)).fit(X_clean)``.
    Works for a bare de-noiser (``denoise``) and for a pipeline ending in one
    (``inverse_transform(transform(X))``, e.g. ``Pipeline([StandardScaler(), est])``, scored
    in the original units). The noise is the same for a fold of the same shape whatever the
    candidate (seeded by ``random_state``). Prefer contiguous folds (``KFold`` without
    shuffling, the default) for motion.

    Examples
    --------
    >>> import numpy as np, gkpca
    >>> X = np.random.default_rng(0).normal(size=(60, 3))
    >>> scorer = gkpca.make_denoise_scorer(0.1)
    >>> scorer(gkpca.PCADenoiser(n_components=3).fit(X), X) < 0
    True
    """
    std = np.asarray(noise_std, dtype=np.float64)
    if not np.all(np.isfinite(std)) or np.any(std < 0):
        raise InputError(f"noise_std must be finite and >= 0, got {noise_std!r}")

    def scorer(estimator: Any, X: ArrayLike, y: Any = None) -> float:
        check_not_sparse(X)
        clean = check_array(X)
        noisy = clean + np.random.default_rng(random_state).normal(size=clean.shape) * std
        if hasattr(estimator, "denoise"):
            Z = estimator.denoise(noisy)
        else:
            Z = estimator.inverse_transform(estimator.transform(noisy))
        return -mean_squared_error(clean, np.asarray(Z, dtype=np.float64))

    scorer.__name__ = f"denoise_scorer(noise_std={noise_std!r})"
    return scorer
