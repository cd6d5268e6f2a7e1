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
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._base import check_int
from .exceptions import InputError

#: Windows de-noised per engine call (a multiple of the engine's batch of 128 rows).
WINDOW_CHUNK = 4096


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
    n, d = A.shape
    if window == 1:
        return np.ascontiguousarray(A)
    view = np.lib.stride_tricks.sliding_window_view(A, window, axis=0)  # (n-w+1, d, w)
    return np.ascontiguousarray(view.transpose(0, 2, 1)).reshape(n - window + 1, window * d)


def window_counts(n: int, window: int) -> NDArray[np.float64]:
    """How many of the ``n - w + 1`` windows contain each of the ``n`` frames.

    Examples
    --------
    >>> window_counts(5, 3)
    array([1., 2., 3., 2., 1.])
    """
    t = np.arange(n)
    last = n - window
    return (np.minimum(t, last) - np.maximum(0, t - window + 1) + 1).astype(np.float64)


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
    n, d = A.shape
    check_length(A, window)
    size = WINDOW_CHUNK if chunk is None else check_int(chunk, "chunk", 1)
    n_windows = n - window + 1
    out = np.zeros((n, d))
    infos = []
    for s0 in range(0, n_windows, size):
        s1 = min(n_windows, s0 + size)
        W = stack_windows(A[s0 : s1 + window - 1], window)
        Z, info = denoise_rows(W)
        Z = np.asarray(Z).reshape(s1 - s0, window, d)
        infos.append(info)
        # offsets from the last to the first: every frame sums its windows in window order
        for j in range(window - 1, -1, -1):
            out[s0 + j : s1 + j] += Z[:, j]
    out /= window_counts(n, window)[:, None]
    return out, infos
