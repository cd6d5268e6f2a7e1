"""TEMPORARY stand-ins for gkpca.temporal.butterworth and gkpca.estimate_noise until the
``temporal`` branch lands (deleted at the merge). Not public API."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray


_CACHE: dict = {}


def _design(order: int, wn: float) -> Any:
    from scipy.signal import butter

    if (order, wn) not in _CACHE:
        _CACHE[(order, wn)] = butter(order, wn)
    return _CACHE[(order, wn)]


def butterworth(X: Any, fps: float, cutoff: float, order: int = 2) -> NDArray[np.float64]:
    from scipy.signal import filtfilt  # test-only dependency: temporary

    A = np.asarray(X, dtype=np.float64)
    b, a = _design(order, cutoff / (0.5 * fps))
    pad = min(3 * max(len(a), len(b)), A.shape[0] - 1)
    return np.ascontiguousarray(filtfilt(b, a, A, axis=0, padlen=pad))


def estimate_noise(X: Any, fps: float = 120.0) -> NDArray[np.float64]:
    A = np.asarray(X, dtype=np.float64)
    D = np.diff(A, n=3, axis=0) / np.sqrt(20.0)
    med = np.median(D, axis=0)
    return np.asarray(1.4826 * np.median(np.abs(D - med), axis=0))
