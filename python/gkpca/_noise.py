"""The noise level of a motion from its high-frequency content (engine: ``gkpca::noise``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._base import check_array, check_float, check_n_jobs
from .exceptions import InputError

__all__ = ["estimate_noise", "noise_floor_ratio"]

#: Fewest frames ``estimate_noise`` accepts (a 4th difference needs 5; the MAD a few more).
MIN_FRAMES = 8


def estimate_noise(
    X: ArrayLike, fps: float = 120.0, *, clean: ArrayLike | None = None, n_jobs: Any = None
) -> NDArray[np.float64]:
    """Estimate the noise std of every coordinate of a motion from its high frequencies.

    Each coordinate's raw estimate is the Gaussian-consistent median absolute deviation of
    its 4th temporal difference divided by ``sqrt(70)`` (the difference's white-noise gain):
    the difference removes smooth motion, the median the few frames where fast movement
    leaks through. The raw estimates are then shrunk, on a log scale, toward their median as
    far as their sampling spread explains their spread (empirical Bayes): equal noise on
    every coordinate is found to within a few per cent even on short clips, and genuinely
    different noise levels keep their own estimate. Measured accuracy on CMU and
    Bandai-Namco clips: ``docs/temporal.md``.

    Clean capture has high frequencies of its own (fast motion that leaks into the
    difference, the capture system's own jitter). When the noise is that small, pass
    ``clean``, clean motion of the same kind (the training motion): only what ``X`` holds
    beyond such motion's high frequencies, scaled to ``X``'s own motion, counts as noise
    (:func:`noise_floor_ratio`; engine ``gkpca::noise::estimate_excess_noise``). A take as
    clean as ``clean`` then reads about 0.

    Parameters
    ----------
    X : array_like of shape (n_frames, n_dims)
        The motion, one pose per row, at least 8 frames.
    fps : float, default 120.0
        Frame rate; checked, but the estimate works in frames and does not depend on it.
    clean : array_like of shape (n_clean_frames, n_dims), optional
        Clean motion of the same kind (at least 16 frames, the same coordinates as ``X``);
        ``X`` then needs at least 16 frames too.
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
    jobs = check_n_jobs(n_jobs)
    if clean is None:
        return _core.estimate_noise(A, fps, n_jobs=jobs)
    ratio = noise_floor_ratio(clean, fps, n_jobs=jobs)
    if ratio.size != A.shape[1]:
        raise InputError(
            f"clean has {ratio.size} coordinates per frame, X has {A.shape[1]} (shape {A.shape})"
        )
    return excess_noise(A, fps, ratio, jobs)[1]


def excess_noise(
    A: NDArray[np.float64], fps: float, ratio: NDArray[np.float64], n_jobs: int | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`estimate_noise` of the checked motion ``A`` (at least 16 frames), plain and
    beyond the noise floor ``ratio`` of :func:`noise_floor_ratio`, in that order."""
    return _core.noise_and_excess(A, fps, ratio, n_jobs)


def noise_floor_ratio(
    clean: ArrayLike, fps: float = 120.0, *, n_jobs: Any = None
) -> NDArray[np.float64]:
    """How much high-frequency content clean motion carries for its motion at two frame steps.

    Per coordinate: :func:`estimate_noise` of ``clean`` over the same estimate taken at two
    frame steps (even and odd frames), where white noise reads the same and motion reads up
    to 16 times more; 0 where that is 0. :func:`estimate_noise` with ``clean=`` uses it to
    leave such content out of the noise; :class:`gkpca.MotionDenoiser` stores it at ``fit``.

    Parameters
    ----------
    clean : array_like of shape (n_frames, n_dims)
        Clean motion, at least 16 frames.
    fps : float, default 120.0
        Frame rate (checked).

    Returns
    -------
    ndarray of shape (n_dims,), values in [0, 1]

    Examples
    --------
    >>> import numpy as np, gkpca
    >>> t = np.arange(600) / 120.0
    >>> rho = gkpca.noise_floor_ratio(np.c_[np.sin(20 * t), np.sin(30 * t)], fps=120.0)
    >>> bool(np.all((rho > 0) & (rho < 0.2)))
    True
    """
    C = check_array(clean, name="clean")
    fps = check_float(fps, "fps", positive=True)
    if C.shape[0] < 2 * MIN_FRAMES:
        raise InputError(
            f"clean has {C.shape[0]} frames (shape {C.shape}); the noise floor needs at least"
            f" {2 * MIN_FRAMES}"
        )
    return _core.noise_floor_ratio(C, fps, n_jobs=check_n_jobs(n_jobs))
