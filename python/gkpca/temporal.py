"""Temporal filters for motion: zero-lag Butterworth, Savitzky–Golay, Gaussian, RTS.

Every filter takes a motion ``X`` of shape (n_frames, n_dims) and filters each column
along the frames, in the Rust engine (``gkpca::temporal``), in parallel over columns. The
Butterworth, Savitzky–Golay and Gaussian filters equal scipy's ``sosfiltfilt(butter(...))``,
``savgol_filter`` and ``ndimage.gaussian_filter1d`` with their default padding (the test
suite checks 1e-10); scipy is not needed to run them. See ``docs/temporal.md``.

Examples
--------
>>> import numpy as np
>>> from gkpca import temporal
>>> rng = np.random.default_rng(0)
>>> t = np.arange(480) / 120.0
>>> X = np.c_[np.sin(2 * np.pi * t), np.cos(2 * np.pi * t)]
>>> noisy = X + rng.normal(0, 0.05, X.shape)
>>> err = lambda Y: float(np.sqrt(np.mean((Y - X) ** 2)))
>>> err(temporal.butterworth(noisy, fps=120.0, cutoff=5.0)) < err(noisy) / 3
True
>>> err(temporal.butterworth(noisy, fps=120.0)) < err(noisy)  # cutoff="auto": Winter's
True
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._base import check_array, check_n_jobs
from .exceptions import InputError

__all__ = ["butterworth", "gaussian", "rts_smooth", "savgol", "winter_analysis", "winter_cutoff"]

#: Highest Butterworth order accepted (the engine checks it).
MAX_ORDER = 16

# Only conversions here: Python values to what the engine's functions take (a matrix of
# float64, real numbers, unsigned counts). The engine (``gkpca::temporal``) checks every range
# (frequencies below Nyquist, orders, odd windows, enough frames for the padding) and its
# errors arrive as ``InputError`` naming the parameter.


def _real(value: Any, name: str) -> float:
    """``value`` as a float (finiteness and sign: the engine's check)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InputError(f"{name} must be a real number, got {value!r}")
    return float(value)


def _count(value: Any, name: str) -> int:
    """``value`` as a non-negative int (the engine takes an unsigned count; its range is the
    engine's check)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise InputError(f"{name} must be an integer, got {value!r}")
    if int(value) < 0:
        raise InputError(f"{name} must be a non-negative integer, got {int(value)}")
    return int(value)


def winter_analysis(
    X: ArrayLike,
    fps: float,
    order: int = 2,
    *,
    n_grid: int = 100,
    fit_from: float = 0.5,
    n_jobs: Any = None,
) -> tuple[float, dict[str, Any]]:
    """Winter's residual analysis: the cutoff and the residual curve it comes from.

    For cutoffs on a grid of ``n_grid`` values in (0, 0.95 × Nyquist], the motion is
    filtered (zero-lag Butterworth of ``order``) and the residual RMS between raw and
    filtered motion is computed, pooled over every coordinate (the pose-space RMS). A
    least-squares line fitted to the noise-dominated part of the curve (cutoffs from
    ``fit_from`` × Nyquist to 0.95 × Nyquist) meets 0 Hz at its intercept, an estimate of the
    noise RMS; the cutoff is the lowest frequency where the residual comes down to that
    intercept (D. A. Winter, *Biomechanics and Motor Control of Human Movement*).

    Parameters
    ----------
    X : array_like of shape (n_frames, n_dims)
        The motion (more frames than the filter's padding: 10 for order 2).
    fps : float
        Frame rate, Hz.
    order : int, default 2
        Order of the Butterworth filter.
    n_grid : int, default 100
        Number of grid cutoffs.
    fit_from : float, default 0.5
        Lower end of the line fit, as a fraction of Nyquist.
    n_jobs : int, optional
        Threads (``None`` or ``-1``: every core).

    Returns
    -------
    cutoff : float
        The cutoff, Hz.
    info : dict
        ``grid`` and ``residual`` (arrays), ``intercept`` and ``slope`` of the noise line.

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca.temporal import winter_analysis
    >>> rng = np.random.default_rng(1)
    >>> t = np.arange(600) / 120.0
    >>> X = np.sin(2 * np.pi * 1.5 * t)[:, None] + rng.normal(0, 0.02, (600, 1))
    >>> fc, info = winter_analysis(X, fps=120.0)
    >>> 2.0 < fc < 15.0, sorted(info)
    (True, ['grid', 'intercept', 'residual', 'slope'])
    """
    A = check_array(X)
    return _core.winter_analysis(
        A,
        _real(fps, "fps"),
        _count(order, "order"),
        _count(n_grid, "n_grid"),
        _real(fit_from, "fit_from"),
        n_jobs=check_n_jobs(n_jobs),
    )


def winter_cutoff(X: ArrayLike, fps: float, order: int = 2, *, n_jobs: Any = None) -> float:
    """The Butterworth cutoff (Hz) chosen by Winter's residual analysis.

    One cutoff for the whole motion: the residual is pooled over every coordinate (see
    :func:`winter_analysis` for the procedure and its settings).

    Parameters
    ----------
    X : array_like of shape (n_frames, n_dims)
        The motion.
    fps : float
        Frame rate, Hz.
    order : int, default 2
        Order of the Butterworth filter.
    n_jobs : int, optional
        Threads (``None`` or ``-1``: every core).

    Returns
    -------
    float
        The cutoff, Hz, below 0.95 × Nyquist.

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca.temporal import winter_cutoff
    >>> rng = np.random.default_rng(2)
    >>> t = np.arange(600) / 120.0
    >>> X = np.c_[np.sin(2 * np.pi * t), np.cos(3 * np.pi * t)] + rng.normal(0, 0.02, (600, 2))
    >>> 1.0 < winter_cutoff(X, fps=120.0) < 15.0
    True
    """
    return winter_analysis(X, fps, order, n_jobs=n_jobs)[0]


def butterworth(
    X: ArrayLike,
    fps: float,
    cutoff: float | str = "auto",
    order: int = 2,
    *,
    n_jobs: Any = None,
) -> NDArray[np.float64]:
    """Zero-lag Butterworth low-pass filter of every coordinate along the frames.

    Equal to ``scipy.signal.sosfiltfilt(scipy.signal.butter(order, cutoff, fs=fps,
    output="sos"), X, axis=0)``: the filter runs forward and backward (no phase lag, the
    magnitude response squared: -6 dB at the cutoff) over the motion extended at each end by
    its point reflection (scipy's odd padding and padlen, 9 frames for order 2), started
    from the steady state.

    Parameters
    ----------
    X : array_like of shape (n_frames, n_dims)
        The motion (more frames than the padding: 10 for order 2).
    fps : float
        Frame rate, Hz.
    cutoff : float or "auto", default "auto"
        Cutoff frequency in Hz, below ``fps / 2``; ``"auto"``: :func:`winter_cutoff`.
    order : int, default 2
        Filter order (1 to 16), the biomechanics convention being 2.
    n_jobs : int, optional
        Threads (``None`` or ``-1``: every core).

    Returns
    -------
    ndarray of shape (n_frames, n_dims)

    Raises
    ------
    InputError
        Bad ``X`` (shape, NaN, too few frames), ``fps``, ``order`` or ``cutoff`` (not > 0,
        or at or above Nyquist).

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca.temporal import butterworth
    >>> t = np.arange(600) / 120.0
    >>> slow, fast = np.sin(2 * np.pi * t), 0.3 * np.sin(2 * np.pi * 30 * t)
    >>> Y = butterworth((slow + fast)[:, None], fps=120.0, cutoff=6.0)
    >>> bool(np.abs(Y[60:-60, 0] - slow[60:-60]).max() < 0.01)  # away from the ends
    True
    """
    A = check_array(X)
    fps = _real(fps, "fps")
    order = _count(order, "order")
    jobs = check_n_jobs(n_jobs)
    if isinstance(cutoff, str):
        if cutoff != "auto":
            raise InputError(f'cutoff must be a frequency in Hz or "auto", got {cutoff!r}')
        fc = _core.winter_analysis(A, fps, order, n_jobs=jobs)[0]
    else:
        fc = _real(cutoff, "cutoff")
    return _core.butterworth(A, fps, fc, order, n_jobs=jobs)


def savgol(
    X: ArrayLike, window_length: int, polyorder: int = 3, *, n_jobs: Any = None
) -> NDArray[np.float64]:
    """Savitzky–Golay smoothing of every coordinate along the frames.

    Equal to ``scipy.signal.savgol_filter(X, window_length, polyorder, axis=0)`` (mode
    ``"interp"``): each frame gets the value of the least-squares polynomial of degree
    ``polyorder`` fitted to the ``window_length`` frames centred on it; the first and last
    ``window_length // 2`` frames that of the polynomial fitted to the first or last window.

    Parameters
    ----------
    X : array_like of shape (n_frames, n_dims)
        The motion, at least ``window_length`` frames.
    window_length : int
        Odd window length, frames.
    polyorder : int, default 3
        Polynomial degree, less than ``window_length``.
    n_jobs : int, optional
        Threads (``None`` or ``-1``: every core).

    Returns
    -------
    ndarray of shape (n_frames, n_dims)

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca.temporal import savgol
    >>> t = np.linspace(0, 1, 50)[:, None]
    >>> cubic = 1 - t + 2 * t**3
    >>> bool(np.allclose(savgol(cubic, 11, 3), cubic))
    True
    """
    A = check_array(X)
    w = _count(window_length, "window_length")
    p = _count(polyorder, "polyorder")
    return _core.savgol(A, w, p, n_jobs=check_n_jobs(n_jobs))


def gaussian(X: ArrayLike, sigma: float, *, n_jobs: Any = None) -> NDArray[np.float64]:
    """Gaussian smoothing of every coordinate along the frames.

    Equal to ``scipy.ndimage.gaussian_filter1d(X, sigma, axis=0)``: a kernel of radius
    ``int(4 sigma + 0.5)`` frames, the motion extended at each end by half-sample symmetric
    reflection (mode ``"reflect"``).

    Parameters
    ----------
    X : array_like of shape (n_frames, n_dims)
        The motion.
    sigma : float
        Standard deviation of the kernel, in frames (> 0).
    n_jobs : int, optional
        Threads (``None`` or ``-1``: every core).

    Returns
    -------
    ndarray of shape (n_frames, n_dims)

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca.temporal import gaussian
    >>> X = np.zeros((21, 1)); X[10] = 1.0
    >>> Y = gaussian(X, sigma=2.0)
    >>> round(float(Y.sum()), 12), int(Y.argmax())
    (1.0, 10)
    """
    A = check_array(X)
    return _core.gaussian(A, _real(sigma, "sigma"), n_jobs=check_n_jobs(n_jobs))


def _per_coordinate(value: Any, name: str) -> list[float] | None:
    """A number or a 1-D array of numbers as a list of floats (its length and values: the
    engine's check)."""
    if value is None:
        return None
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        return [float(value)]
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf" or arr.ndim != 1:
        raise InputError(f"{name} must be a number or a 1-D array of numbers, got {value!r}")
    return [float(v) for v in arr]


def rts_smooth(
    X: ArrayLike,
    fps: float,
    noise_std: ArrayLike | float | None = None,
    process_std: ArrayLike | float | None = None,
    *,
    cutoff: float | None = None,
    n_jobs: Any = None,
) -> NDArray[np.float64]:
    """Rauch–Tung–Striebel smoothing with a constant-velocity Kalman model per coordinate.

    The state is position and velocity; the acceleration is white noise of spectral density
    ``process_std**2`` (``Q = q [[dt³/3, dt²/2], [dt²/2, dt]]``); the measurement is the
    position with noise std ``noise_std``. A Kalman filter runs forward and the RTS pass
    backward. The smoother of this model is the cubic smoothing spline, with the response
    ``1 / (1 + (f / f_c)**4)``, ``(2π f_c)**4 = q / (r dt)``: the shape of a zero-lag order-2
    Butterworth.

    Parameters
    ----------
    X : array_like of shape (n_frames, n_dims)
        The motion.
    fps : float
        Frame rate, Hz.
    noise_std : float or array_like of shape (n_dims,), optional
        Measurement noise std; default :func:`gkpca.estimate_noise`. A coordinate with 0
        passes unchanged.
    process_std : float or array_like of shape (n_dims,), optional
        Square root of the acceleration noise's spectral density (units / s^1.5); default
        ``noise_std * sqrt(dt) * (2π f_c)**2``, with ``f_c`` = ``cutoff``: the smoother then
        has the pass band of an order-2 zero-lag Butterworth at ``f_c``.
    cutoff : float, optional
        ``f_c`` of the default process noise, Hz; default :func:`winter_cutoff`.
    n_jobs : int, optional
        Threads (``None`` or ``-1``: every core).

    Returns
    -------
    ndarray of shape (n_frames, n_dims)

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca.temporal import rts_smooth
    >>> rng = np.random.default_rng(0)
    >>> t = np.arange(600) / 120.0
    >>> X = np.c_[np.sin(2 * np.pi * t), np.cos(2 * np.pi * t)]
    >>> noisy = X + rng.normal(0, 0.05, X.shape)
    >>> Y = rts_smooth(noisy, fps=120.0)
    >>> bool(np.sqrt(np.mean((Y - X) ** 2)) < 0.7 * np.sqrt(np.mean((noisy - X) ** 2)))
    True
    """
    A = check_array(X)
    r = _per_coordinate(noise_std, "noise_std")
    q = _per_coordinate(process_std, "process_std")
    fc = None if cutoff is None else _real(cutoff, "cutoff")
    return _core.rts_smooth(A, _real(fps, "fps"), r, q, fc, n_jobs=check_n_jobs(n_jobs))
