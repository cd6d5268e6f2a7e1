"""Shared machinery of the estimators: parameters, validation, diagnostics."""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._checks import ObjectInputError as ObjectInputError
from ._checks import check_array as check_array
from ._checks import check_choice as check_choice
from ._checks import check_float as check_float
from ._checks import check_int as check_int
from ._checks import check_n_jobs as check_n_jobs
from ._checks import check_not_sparse as check_not_sparse
from ._checks import mean_squared_error as mean_squared_error
from ._sklearn import SklearnMixin
from .exceptions import InputError, NotFittedError

#: Rows sampled (evenly spaced, deterministic) to estimate the median pairwise distance.
MEDIAN_SAMPLE = 2000


# -- parameter constraints ------------------------------------------------------------------
# Each estimator declares ``_parameter_constraints``: parameter name -> a list of what it may
# be (``None`` when None is allowed, and one constraint object), as scikit-learn's estimators
# do. ``fit`` checks the table once (``validate_params``); ``denoise``/``transform`` reuse the
# checked values and check again only the parameters changed by ``set_params`` since.


@dataclass(frozen=True)
class Integer:
    """An integer ``>= low`` (and ``<= high``: a number, or the name of a bound known at fit
    such as ``"n_samples"``; unknown bounds are not checked)."""

    low: int
    high: int | str | None = None

    def check(self, value: Any, name: str, bounds: dict[str, int]) -> int:
        high = bounds.get(self.high) if isinstance(self.high, str) else self.high
        return check_int(value, name, self.low, high)


@dataclass(frozen=True)
class Real:
    """A finite real number, ``> 0`` when ``positive`` (else ``>= 0``), ``<= high`` if given."""

    positive: bool = False
    high: float | None = None

    def check(self, value: Any, name: str, bounds: dict[str, int]) -> float:
        v = check_float(value, name, positive=self.positive)
        if self.high is not None and v > self.high:
            low = "(0" if self.positive else "[0"
            raise InputError(f"{name} must be in {low}, {self.high:g}], got {v}")
        return v


@dataclass(frozen=True)
class Options:
    """One of ``choices``."""

    choices: tuple[str, ...]

    def check(self, value: Any, name: str, bounds: dict[str, int]) -> str:
        return check_choice(value, name, self.choices)


class Threads:
    """``n_jobs``: ``None`` or -1 (every core), or an integer ``>= 1`` (see ``check_n_jobs``)."""

    def check(self, value: Any, name: str, bounds: dict[str, int]) -> int | None:
        return check_n_jobs(value)


class Seed:
    """``random_state``: ``None``, an integer in ``[0, 2**64)`` or a NumPy generator (kept as
    given; the seed is drawn from it at fit)."""

    def check(self, value: Any, name: str, bounds: dict[str, int]) -> Any:
        if value is None or isinstance(value, (np.random.Generator, np.random.RandomState)):
            return value
        v = check_int(value, name, 0)
        if v >= 2**64:
            raise InputError(f"{name} must be below 2**64, got {v}")
        return v


def validate_params(
    est: Any,
    names: Any = None,
    **bounds: int,
) -> dict[str, Any]:
    """Check ``est``'s parameters against its ``_parameter_constraints`` table and return
    the checked values (integers as ``int``, reals as ``float``; ``None`` where allowed).

    ``names`` restricts the check to those parameters; ``bounds`` give the limits known at
    fit (``n_samples=...``). The first bad parameter raises ``InputError`` naming it.

    Examples
    --------
    >>> class Est:
    ...     _parameter_constraints = {"k": [None, Integer(1, "n_samples")], "tol": [Real()]}
    ...     k, tol = 3, 0
    >>> validate_params(Est(), n_samples=5)
    {'k': 3, 'tol': 0.0}
    >>> validate_params(Est(), n_samples=2)
    Traceback (most recent call last):
    ...
    _core.InputError: k must be in [1, 2], got 3
    """
    table: dict[str, list[Any]] = type(est)._parameter_constraints
    return check_params(table, {n: getattr(est, n) for n in table}, names, **bounds)


def check_params(
    table: dict[str, list[Any]], values: dict[str, Any], names: Any = None, **bounds: int
) -> dict[str, Any]:
    """:func:`validate_params` for plain values (a function's arguments) instead of an
    estimator's attributes.

    Examples
    --------
    >>> check_params({"sigma": [None, Real(positive=True)]}, {"sigma": 2})
    {'sigma': 2.0}
    """
    out: dict[str, Any] = {}
    for name in table if names is None else names:
        allowed = table[name]
        value = values[name]
        if value is None and None in allowed:
            out[name] = None
            continue
        (rule,) = [a for a in allowed if a is not None]
        out[name] = rule.check(value, name, bounds)
    return out


def median_distance(X: ArrayLike) -> float:
    """The median Euclidean distance between distinct rows of ``X``: the default ``sigma``.

    For more than ``MEDIAN_SAMPLE`` rows, the median is taken over ``MEDIAN_SAMPLE`` evenly
    spaced rows (deterministic). Returns 1.0 when every row is identical.

    Examples
    --------
    >>> median_distance([[0.0], [1.0], [3.0]])
    2.0
    """
    A = check_array(X)
    if A.shape[0] > MEDIAN_SAMPLE:
        A = A[np.linspace(0, A.shape[0] - 1, MEDIAN_SAMPLE).astype(np.int64)]
    # centred and scaled to unit magnitude: identical rows give exactly 0 (no rounding residue
    # of the Gram trick), and huge or tiny values neither overflow nor underflow
    if bool(np.all(A == A[0])):
        return 1.0
    A = A - A.mean(axis=0)
    scale = float(np.max(np.abs(A)))
    A = A / scale
    sq = np.einsum("ij,ij->i", A, A)
    d2 = sq[:, None] + sq[None, :] - 2.0 * (A @ A.T)
    # below the rounding of the Gram trick (about 1e-15 of the norms): a zero distance
    d2[d2 <= 1e-13 * (sq[:, None] + sq[None, :])] = 0.0
    iu = np.triu_indices(A.shape[0], k=1)
    if iu[0].size == 0:
        return 1.0
    med = float(np.median(np.sqrt(d2[iu]))) * scale
    return med if med > 0 and np.isfinite(med) else 1.0


@dataclass(frozen=True)
class DenoiseInfo:
    """Per-pose diagnostics of the last ``denoise`` call.

    Attributes
    ----------
    n_iter : ndarray of int64
        Fixed-point iterations per pose (0 for exact pre-images).
    converged : ndarray of bool
        Whether the step tolerance was reached.
    restarted : ndarray of bool
        Whether the iteration restarted from the nearest training pose after its denominator
        collapsed.
    flagged : ndarray of bool
        Whether the restart collapsed too and the best candidate seen was returned
        (``preimage="kwok-tsang"``: whether a neighbour was left out because the Gaussian's
        inverse is undefined at its feature distance).
    feature_distance : ndarray of float64
        Final feature-space distance ``|Phi(z) - P Phi(x)|^2``.

    Examples
    --------
    >>> import numpy as np
    >>> info = DenoiseInfo(np.array([3]), np.array([True]), np.array([False]),
    ...                    np.array([False]), np.array([0.1]))
    >>> info.n_converged
    1
    """

    n_iter: NDArray[np.int64]
    converged: NDArray[np.bool_]
    restarted: NDArray[np.bool_]
    flagged: NDArray[np.bool_]
    feature_distance: NDArray[np.float64]

    @property
    def n_converged(self) -> int:
        """Number of poses whose iteration converged."""
        return int(np.count_nonzero(self.converged))

    @property
    def n_flagged(self) -> int:
        """Number of flagged poses."""
        return int(np.count_nonzero(self.flagged))

    def __repr__(self) -> str:
        """One line of counts instead of the per-pose arrays.

        Examples
        --------
        >>> import numpy as np
        >>> yes, no = np.array([True, True]), np.array([False, False])
        >>> info = DenoiseInfo(np.array([3, 5]), yes, np.array([False, True]), no,
        ...                    np.array([0.1, 0.3]))
        >>> info  # doctest: +ELLIPSIS
        DenoiseInfo(poses=2, converged=2, restarted=1, flagged=0, mean_iter=4, ...=0.2)
        """
        n = int(np.size(self.converged))
        it = float(np.mean(self.n_iter)) if n else 0.0
        fd = float(np.mean(self.feature_distance)) if n else 0.0
        return (
            f"DenoiseInfo(poses={n}, converged={self.n_converged}, "
            f"restarted={int(np.count_nonzero(self.restarted))}, flagged={self.n_flagged}, "
            f"mean_iter={it:.4g}, mean_feature_distance={fd:.4g})"
        )

    __str__ = __repr__


class BaseDenoiser(SklearnMixin):
    """scikit-learn style base: ``get_params``/``set_params`` from the ``__init__`` signature,
    a readable ``repr``, fitted-state checks and the shared ``score``.

    ``__init__`` of a subclass only stores its arguments; ``fit`` validates them against
    the class's ``_parameter_constraints`` table (:func:`validate_params`).
    """

    _parameter_constraints: dict[str, list[Any]] = {}

    def _validate_params(self, **bounds: int) -> dict[str, Any]:
        """Check every parameter of the table (at fit) and remember the checked values."""
        checked = validate_params(self, **bounds)
        self._checked_params = (self._raw_params(), checked)
        return dict(checked)

    def _params(self, *names: str) -> dict[str, Any]:
        """The checked values of ``names`` (for ``denoise``/``transform``): those checked at
        fit, or checked again once when ``set_params`` changed any of them since."""
        raw = self._raw_params()
        seen: tuple[dict[str, Any], dict[str, Any]] | None = getattr(self, "_checked_params", None)
        if seen is None or any(
            n not in seen[0] or not _unchanged(raw[n], seen[0][n]) for n in names
        ):
            fresh = validate_params(self, names)
            merged = dict(seen[1]) if seen is not None else {}
            merged.update(fresh)
            old = dict(seen[0]) if seen is not None else {}
            old.update({n: raw[n] for n in names})
            self._checked_params = (old, merged)
            return {n: fresh[n] for n in names}
        return {n: seen[1][n] for n in names}

    def _raw_params(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in type(self)._parameter_constraints}

    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p for p in sig.parameters if p != "self"]

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """Parameters of this estimator, as passed to ``__init__``.

        Examples
        --------
        >>> from gkpca import KernelPCADenoiser
        >>> KernelPCADenoiser(sigma=2.0).get_params()["sigma"]
        2.0
        """
        return {name: getattr(self, name) for name in self._param_names()}

    def set_params(self, **params: Any) -> BaseDenoiser:
        """Set parameters; unknown names raise ``InputError``.

        Examples
        --------
        >>> from gkpca import KernelPCADenoiser
        >>> KernelPCADenoiser().set_params(n_components=4).n_components
        4
        """
        valid = set(self._param_names())
        for key, value in params.items():
            if key not in valid:
                raise InputError(
                    f"invalid parameter {key!r} for {type(self).__name__}; valid: {sorted(valid)}"
                )
            setattr(self, key, value)
        return self

    def __repr__(self) -> str:
        sig = inspect.signature(type(self).__init__)
        changed = [
            f"{k}={v!r}"
            for k, v in self.get_params().items()
            if sig.parameters[k].default is inspect.Parameter.empty
            or not _same(v, sig.parameters[k].default)
        ]
        return f"{type(self).__name__}({', '.join(changed)})"

    def _check_fitted(self) -> None:
        if not hasattr(self, "n_features_in_"):
            raise NotFittedError(
                f"this {type(self).__name__} instance is not fitted yet; call fit(X) first"
            )

    def _check_input(self, X: ArrayLike, name: str = "X") -> NDArray[np.float64]:
        self._check_fitted()
        A = check_array(X, name)
        if A.shape[1] != self.n_features_in_:
            raise InputError(
                f"{name} has {A.shape[1]} features, but {type(self).__name__} is expecting "
                f"{self.n_features_in_} features as input (values per pose; shape {A.shape})"
            )
        return A

    def denoise(self, X: ArrayLike) -> NDArray[np.float64]:  # pragma: no cover - abstract
        raise NotImplementedError

    def score(
        self, X_noisy: ArrayLike, X_clean: ArrayLike | None = None, y: object = None
    ) -> float:
        """Negative mean squared pose error of de-noising ``X_noisy`` against ``X_clean``.

        ``-1/N sum_i |x_i - x^_i|^2`` (the seed's C, negated so that larger is better, as
        scikit-learn's model selection expects). ``X_clean`` is required: without it (as in
        ``GridSearchCV(est, grid).fit(X)``) this raises an error saying how to grid-search
        instead (:func:`gkpca.make_denoise_scorer`, :func:`gkpca.tune`). ``y`` is refused:
        ``Pipeline.score(X, y)`` passes it on untransformed, which for a de-noiser after a
        scaler would compare poses in different units; score a pipeline with
        :func:`gkpca.make_denoise_scorer` instead.

        Examples
        --------
        >>> import numpy as np
        >>> from gkpca import PCADenoiser
        >>> X = np.random.default_rng(0).normal(size=(20, 3))
        >>> PCADenoiser(n_components=3).fit(X).score(X, X) > -1e-20
        True
        """
        noisy = self._check_input(X_noisy, "X")
        if y is not None:
            raise InputError(
                f"{type(self).__name__}.score(X_noisy, X_clean) got y=: a Pipeline passes its "
                "target on unscaled, so it would score poses against a clean target in other "
                "units; score a pipeline with gkpca.make_denoise_scorer(noise_std)"
            )
        if X_clean is None:
            return self._no_target()  # type: ignore[no-any-return]
        refused = self._refuse_pipeline_target()
        if refused is not None:
            return refused  # type: ignore[no-any-return]
        clean = self._check_input(X_clean, "X_clean")
        if noisy.shape != clean.shape:
            raise InputError(
                f"X_noisy and X_clean must have the same shape, got {noisy.shape} and {clean.shape}"
            )
        return -mean_squared_error(clean, np.asarray(self.denoise(noisy)))


def _unchanged(a: Any, b: Any) -> bool:
    """Whether a parameter still holds the value it was checked with."""
    if a is b:
        return True
    try:
        return type(a) is type(b) and bool(a == b)
    except Exception:  # arrays and other exotic values
        return False


def _same(a: Any, b: Any) -> bool:
    try:
        return bool(a == b) and type(a) is type(b)
    except Exception:  # arrays and other exotic values
        return False
