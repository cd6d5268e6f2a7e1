"""The noise level of a motion from its high-frequency content (engine: ``gkpca::noise``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._base import check_array, check_float, check_n_jobs
from .exceptions import InputError

__all__ = ["estimate_noise"]

#: Fewest frames ``estimate_noise`` accepts (a 4th difference needs 5; the MAD a few more).
MIN_FRAMES = 8


def estimate_noise(X: ArrayLike, fps: float = 120.0, *, n_jobs: Any = None) -> NDArray[np.float64]:
    """Estimate the noise std of every coordinate of a motion from its high frequencies.

    Each coordinate's raw estimate is the Gaussian-consistent median absolute deviation of
    its 4th temporal difference divided by ``sqrt(70)`` (the difference's white-noise gain):
    the difference removes smooth motion, the median the few frames where fast movement
    leaks through. The raw estimates are then shrunk, on a log scale, toward their median as
    far as their sampling spread explains their spread (empirical Bayes): equal noise on
    every coordinate is found to within a few per cent even on short clips, and genuinely
    different noise levels keep their own estimate. Measured accuracy on CMU and
    Bandai-Namco clips: ``docs/temporal.md``.

    Parameters
    ----------
    X : array_like of shape (n_frames, n_dims)
        The motion, one pose per row, at least 8 frames.
    fps : float, default 120.0
        Frame rate; checked, but the estimate works in frames and does not depend on it.
    n_jobs : int, optional
        Threads (``None`` or ``-1``: every core).

    Returns
    -------
    ndarray of shape (n_dims,)
        The noise std of each coordinate, in the units of ``X``. Coordinates that are
        constant, or polynomials of degree at most 3, get 0.

    Raises
    ------
    InputError
        ``X`` is not a finite 2-D array of at least 8 frames, or ``fps`` is not > 0.

    Examples
    --------
    >>> import numpy as np, gkpca
    >>> rng = np.random.default_rng(0)
    >>> t = np.arange(600) / 120.0
    >>> X = np.c_[np.sin(t), np.cos(2 * t), t**2] + rng.normal(0, 0.05, (600, 3))
    >>> np.round(gkpca.estimate_noise(X, fps=120.0), 2)
    array([0.05, 0.05, 0.05])
    """
    A = check_array(X)
    fps = check_float(fps, "fps", positive=True)
    if A.shape[0] < MIN_FRAMES:
        raise InputError(
            f"X has {A.shape[0]} frames (shape {A.shape}); estimating the noise needs at least"
            f" {MIN_FRAMES}"
        )
    return _core.estimate_noise(A, fps, n_jobs=check_n_jobs(n_jobs))
