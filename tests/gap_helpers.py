"""Shared helpers for the gap tests (not a conftest: plain functions)."""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline


def spline_fill(Y: np.ndarray) -> np.ndarray:
    """Cubic-spline interpolation along frames of every column (the oracle baseline)."""
    out = Y.copy()
    t = np.arange(Y.shape[0])
    for j in range(Y.shape[1]):
        m = np.isnan(Y[:, j])
        if m.any():
            out[m, j] = CubicSpline(t[~m], Y[~m, j])(t[m])
    return out
