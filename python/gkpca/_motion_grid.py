"""The grid that :class:`gkpca.MotionDenoiser` tunes over, and the small helpers its tuning
(``_tune_motion``) and its ``denoise`` share.

Both ``_motion_denoiser`` (the estimator) and ``_tune_motion`` (the one-pass tuning it calls at
``fit``) import these from here, so the tuning does not import the estimator back.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from . import temporal
from ._base import median_distance
from ._windows import stack_windows

#: The noise ladder, as multiples of the training poses' mean per-coordinate sd.
LEVELS: tuple[float, ...] = (0.01, 0.025, 0.06, 0.15, 0.35, 0.7, 1.5)
#: Temporal windows of the kernel stage (those longer than a quarter of a block are dropped).
WINDOWS: tuple[int, ...] = (1, 3)
#: Kernel widths, as multiples of the median distance between training samples (windows).
SIGMA_FACTORS: tuple[float, ...] = (1.0, 2.0, 4.0)
#: Feature-space axes searched (clipped to the basis).
K_LADDER: tuple[int, ...] = (32, 64, 128, 256, 512)
#: Regularised pre-image weights searched (0: the seed's fixed point).
LAMBDAS: tuple[float, ...] = (0.0,)
#: Butterworth cutoffs of the temporal stage alone, as fractions of the frame rate.
CUTOFF_FRACTIONS: tuple[float, ...] = (
    0.004,
    0.0083,
    0.0125,
    0.018,
    0.025,
    0.035,
    0.05,
    0.07,
    0.1,
    0.15,
    0.22,
)
#: Butterworth cutoffs after the kernel stage (fractions of the frame rate).
AFTER_FRACTIONS: tuple[float, ...] = (0.035, 0.05, 0.07, 0.1, 0.15)
#: Fallback threshold: this factor times the 99th percentile of the held-out frames'
#: feature-space distance at the rung's noise level.
FALLBACK_FACTOR = 2.0
FALLBACK_QUANTILE = 0.99
#: Butterworth order of the temporal stage.
ORDER = 2


def _lowpass(X: NDArray[np.float64], fps: float, cutoff: float) -> NDArray[np.float64]:
    """The zero-lag Butterworth low-pass of the temporal stage (the engine's)."""
    return temporal.butterworth(X, fps, cutoff=float(cutoff), order=ORDER)


def _median_window_distance(A: NDArray[np.float64], w: int) -> float:
    return median_distance(stack_windows(A, w))
