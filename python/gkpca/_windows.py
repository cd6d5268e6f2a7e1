"""Temporal windows: de-noise ``w`` consecutive frames at once.

With ``window=w`` an estimator's samples are windows of ``w`` consecutive frames, each
flattened to ``w * d`` values (frame ``t`` first, then ``t + 1``, ...). A motion of ``n``
frames has ``n - w + 1`` windows; every window is de-noised, and each output frame is the mean
of its de-noised copies in the (up to ``w``) windows that contain it, so the output has exactly
the input's frames (the first and last ``w - 1`` frames are covered by fewer windows).

De-noising runs over chunks of at most :data:`WINDOW_CHUNK` windows, carrying the ``w - 1``
frames of overlap, so a long motion never has all its windows in memory; the chunk size is a
multiple of the engine's batch of 128 rows and the overlaps are summed in window order, so the
result does not depend on it.

The windowing itself is the engine's (``gkpca::model::{stack_windows, window_counts,
denoise_windowed}`` through ``_core``); this module checks the Python-side arguments.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._checks import check_int
from .exceptions import InputError

#: Windows de-noised per engine call (a multiple of the engine's batch of 128 rows).
WINDOW_CHUNK: int = _core.WINDOW_CHUNK


def check_window(window: Any) -> int:
    """Check the ``window`` parameter: an integer ``>= 1``.

    Examples
    --------
    >>> check_window(5)
    5
    """
    return check_int(window, "window", 1)


def check_length(A: NDArray[np.float64], window: int, name: str = "X") -> None:
    """Raise ``InputError`` when the motion ``A`` has fewer frames than ``window``.

    Examples
    --------
    >>> import numpy as np
    >>> try:
    ...     check_length(np.zeros((3, 2)), 5)
    ... except InputError as e:
    ...     print(e)
    X has 3 frames, fewer than window=5 (shape (3, 2)); a motion needs at least window frames
    """
    if A.shape[0] < window:
        raise InputError(
            f"{name} has {A.shape[0]} frames, fewer than window={window} (shape {A.shape}); "
            "a motion needs at least window frames"
        )


def stack_windows(A: NDArray[np.float64], window: int) -> NDArray[np.float64]:
    """The ``n - w + 1`` windows of ``w`` consecutive frames of ``A`` (n × d), one per row
    (``w * d`` values, frame by frame), as a new C-contiguous array.

    Examples
    --------
    >>> import numpy as np
    >>> stack_windows(np.arange(8.0).reshape(4, 2), 2)
    array([[0., 1., 2., 3.],
           [2., 3., 4., 5.],
           [4., 5., 6., 7.]])
    """
    return _core.stack_windows(np.ascontiguousarray(A, dtype=np.float64), window)


def window_counts(n: int, window: int) -> NDArray[np.float64]:
    """How many of the ``n - w + 1`` windows contain each of the ``n`` frames.

    Examples
    --------
    >>> window_counts(5, 3)
    array([1., 2., 3., 2., 1.])
    """
    return _core.window_counts(n, window)


def denoise_windowed(
    A: NDArray[np.float64],
    window: int,
    denoise_rows: Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], Any]],
    chunk: int | None = None,
) -> tuple[NDArray[np.float64], list[Any]]:
    """De-noise the motion ``A`` (n × d) window by window and average the overlaps.

    ``denoise_rows`` maps a matrix of windows (m × w·d) to its de-noised windows and any
    per-window diagnostics; it is called once per chunk of at most ``chunk`` windows (default
    :data:`WINDOW_CHUNK`). Returns the de-noised motion (n × d) and the diagnostics of every
    chunk, in order.

    Examples
    --------
    >>> import numpy as np
    >>> A = np.arange(10.0).reshape(5, 2)
    >>> Z, _ = denoise_windowed(A, 3, lambda W: (W, None), chunk=2)
    >>> bool(np.allclose(Z, A))
    True
    """
    check_length(A, window)
    size = WINDOW_CHUNK if chunk is None else check_int(chunk, "chunk", 1)

    def rows(W: NDArray[np.float64]) -> tuple[NDArray[np.float64], Any]:
        Z, info = denoise_rows(W)
        return np.ascontiguousarray(np.asarray(Z, dtype=np.float64).reshape(W.shape)), info

    out, infos = _core.denoise_windowed(
        np.ascontiguousarray(A, dtype=np.float64), window, rows, size
    )
    return out, list(infos)
