"""Exceptions raised by gkpca.

``InputError`` (a ``ValueError``) is raised for bad input anywhere in the package, by the
Python layer and by the Rust engine alike; ``NumericalError`` (a ``RuntimeError``) for a
numerical failure inside the engine; ``NotFittedError`` when an estimator is used before
``fit``.
"""

from __future__ import annotations

from ._core import InputError, NumericalError

__all__ = ["InputError", "NotFittedError", "NumericalError"]


class NotFittedError(ValueError, AttributeError):
    """An estimator was used before ``fit``.

    A subclass of both ``ValueError`` and ``AttributeError``, as in scikit-learn.

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca import KernelPCADenoiser, NotFittedError
    >>> try:
    ...     KernelPCADenoiser().denoise(np.zeros((2, 3)))
    ... except NotFittedError as e:
    ...     print(type(e).__name__)
    NotFittedError
    """
