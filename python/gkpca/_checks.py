"""Checks of arrays and scalar arguments, shared by every module of the package.

The lowest layer of the estimators: it imports nothing of gkpca but ``exceptions``, so that
``_sklearn`` (the scikit-learn mixin), ``_windows`` and ``_base`` (parameters, the base
de-noiser) all build on it without importing each other in a circle.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .exceptions import InputError


def check_not_sparse(X: Any, name: str = "X") -> None:
    """Refuse SciPy sparse matrices and arrays with a clear message.

    Examples
    --------
    >>> check_not_sparse([[1.0]])
    """
    if hasattr(X, "tocsr") and hasattr(X, "nnz"):
        raise InputError(
            f"Sparse data was passed for {name} ({type(X).__name__}, shape {X.shape}), but "
            "dense data is required: poses are dense; use X.toarray()"
        )


class ObjectInputError(InputError, TypeError):
    """An object array holding something other than real numbers: an ``InputError`` that is
    also a ``TypeError`` (what NumPy and scikit-learn raise for it)."""


def check_array(X: ArrayLike, name: str = "X") -> NDArray[np.float64]:
    """Convert ``X`` to a C-contiguous float64 matrix of poses, or raise ``InputError``.

    Parameters
    ----------
    X : array_like of shape (n_frames, n_values)
        Real numbers; integers and booleans are converted.
    name : str
        The argument's name, used in error messages.

    Returns
    -------
    ndarray of shape (n_frames, n_values), float64

    Examples
    --------
    >>> check_array([[1, 2], [3, 4]]).dtype
    dtype('float64')
    """
    check_not_sparse(X, name)
    arr = np.asarray(X)
    if arr.dtype.kind == "c":
        raise InputError(
            f"{name} must hold real numbers: Complex data not supported (dtype {arr.dtype}, "
            f"shape {arr.shape})"
        )
    if arr.dtype.kind == "O":
        # objects holding real numbers convert (as scikit-learn's estimators do)
        try:
            arr = arr.astype(np.float64)
        except (TypeError, ValueError) as exc:
            raise ObjectInputError(
                f"{name} must hold real numbers, got dtype object (shape {arr.shape}) with a "
                f"value that is not one: {exc}"
            ) from None
    if arr.dtype.kind not in "biuf":
        raise InputError(
            f"{name} must hold real numbers, got dtype {arr.dtype} (shape {arr.shape})"
        )
    if arr.ndim != 2:
        raise InputError(
            f"{name} must be 2-D (frames × values), got shape {arr.shape}. Reshape your data "
            "either using array.reshape(-1, 1) if it has a single value per pose or "
            "array.reshape(1, -1) if it is a single pose"
        )
    if arr.shape[0] == 0:
        raise InputError(
            f"{name} has no rows: 0 sample(s) (shape={arr.shape}) while a minimum of 1 is "
            "required; at least one pose is required"
        )
    if arr.shape[1] == 0:
        raise InputError(
            f"{name} has no columns: 0 feature(s) (shape={arr.shape}) while a minimum of 1 is "
            "required."
        )
    out = np.ascontiguousarray(arr, dtype=np.float64)
    bad = ~np.isfinite(out)
    if bad.any():
        r, c = (int(v) for v in np.argwhere(bad)[0])
        raise InputError(
            f"{name} contains a non-finite value ({out[r, c]}: NaN or inf) at row {r}, column {c}"
            f" (shape {out.shape})"
        )
    return out


def check_int(value: Any, name: str, low: int, high: int | None = None) -> int:
    """Check that ``value`` is an integer in ``[low, high]``; return it as ``int``.

    Examples
    --------
    >>> check_int(3, "k", 1, 5)
    3
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InputError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if v < low or (high is not None and v > high):
        rng = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise InputError(f"{name} must be {rng}, got {v}")
    return v


def check_float(value: Any, name: str, *, positive: bool = False) -> float:
    """Check that ``value`` is a finite real number (``> 0`` if ``positive``, else ``>= 0``).

    Examples
    --------
    >>> check_float(0.5, "tol")
    0.5
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if not np.isfinite(v) or (v <= 0 if positive else v < 0):
        raise InputError(f"{name} must be finite and {'> 0' if positive else '>= 0'}, got {v}")
    return v


def check_choice(value: Any, name: str, choices: tuple[str, ...]) -> str:
    """Check that ``value`` is one of ``choices``.

    Examples
    --------
    >>> check_choice("input", "init", ("input", "nearest"))
    'input'
    """
    if value not in choices:
        raise InputError(f"{name} must be one of {choices}, got {value!r}")
    return str(value)


def check_n_jobs(n_jobs: Any) -> int | None:
    """``None`` or ``-1``: every core (rayon's pool); otherwise an integer ``>= 1``.

    Examples
    --------
    >>> check_n_jobs(-1) is None
    True
    """
    if n_jobs is None or (not isinstance(n_jobs, bool) and n_jobs == -1):
        return None
    # the engine bounds a pool by the cores; a huge count must still convert to usize
    return min(check_int(n_jobs, "n_jobs", 1), 1 << 16)


def mean_squared_error(X: ArrayLike, Y: ArrayLike) -> float:
    """The seed's error ``C = 1/N sum_i |x_i - y_i|^2`` (squared norm per pose, averaged).

    Examples
    --------
    >>> mean_squared_error([[0.0, 0.0]], [[3.0, 4.0]])
    25.0
    """
    A = np.asarray(X, dtype=np.float64)
    B = np.asarray(Y, dtype=np.float64)
    if A.shape != B.shape:
        raise InputError(f"shapes differ: {A.shape} and {B.shape}")
    return float(np.mean(np.sum((A - B) ** 2, axis=1)))
