"""Gap-filling baselines for the gaps-and-spikes evaluation (:mod:`.gaps`).

Each takes poses with NaN where missing (frames x values) and returns complete poses; observed
values are returned unchanged. Columns are filled independently (interpolation) or from the
take's own inter-marker correlations (PCA), never from training motion.

- :func:`fill_linear`: linear interpolation in time per column (numpy); before the first and
  after the last observed frame the nearest observed value is held;
- :func:`fill_spline`: cubic-spline interpolation in time per column (scipy's
  ``CubicSpline``, not-a-knot ends, imported lazily: the evaluation is a development tool run
  with the test dependencies; gkpca's runtime needs numpy only); outside the observed range
  the nearest observed value is held (a spline's extrapolation diverges);
- :func:`fill_pca`: iterative PCA reconstruction in the style of Gløersen & Federolf (2016,
  PLoS ONE 11(3): e0152616): start from linear interpolation, then repeatedly fit PCA on the
  whole take (columns centred and scaled to unit variance) and replace the missing values by
  their reconstruction from the components that explain ``variance`` of the variance, until
  the filled values change by less than ``tol`` (relative) or ``max_iter``. Gløersen &
  Federolf weight markers by their distance to the gap and use complete frames only; the
  iterative form here (Federolf 2013's "PCA-based reconstruction") also uses frames with other
  gaps, which whole-frame gaps need.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["fill_linear", "fill_spline", "fill_pca"]


def _check(X: Any) -> NDArray[np.float64]:
    A = np.array(X, dtype=np.float64)
    if A.ndim != 2:
        raise ValueError(f"poses must be 2-D, got shape {A.shape}")
    if np.isinf(A).any():
        raise ValueError("poses has an infinite value")
    bad = np.isnan(A).all(axis=0)
    if bad.any():
        raise ValueError(
            f"column {int(np.argmax(bad))} has no observed value: it cannot be interpolated"
        )
    return A


def fill_linear(X: Any) -> NDArray[np.float64]:
    """Linear interpolation over time, per column.

    Examples
    --------
    >>> import numpy as np
    >>> fill_linear(np.array([[0.0], [np.nan], [2.0], [np.nan]]))[:, 0].tolist()
    [0.0, 1.0, 2.0, 2.0]
    """
    A = _check(X)
    t = np.arange(A.shape[0], dtype=float)
    for c in np.flatnonzero(np.isnan(A).any(axis=0)):
        ok = ~np.isnan(A[:, c])
        A[~ok, c] = np.interp(t[~ok], t[ok], A[ok, c])
    return A


def fill_spline(X: Any) -> NDArray[np.float64]:
    """Cubic-spline interpolation over time, per column (scipy, imported here).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(10.0)
    >>> x = t**2; x[4:6] = np.nan
    >>> np.round(fill_spline(x[:, None])[4:6, 0], 9).tolist()
    [16.0, 25.0]
    """
    from scipy.interpolate import CubicSpline

    A = _check(X)
    t = np.arange(A.shape[0], dtype=float)
    for c in np.flatnonzero(np.isnan(A).any(axis=0)):
        ok = ~np.isnan(A[:, c])
        tk, vk = t[ok], A[ok, c]
        miss = ~ok
        if len(tk) < 4:  # too few points for a cubic: linear
            A[miss, c] = np.interp(t[miss], tk, vk)
            continue
        inside = miss & (t > tk[0]) & (t < tk[-1])
        A[inside, c] = CubicSpline(tk, vk, bc_type="not-a-knot")(t[inside])
        A[miss & (t < tk[0]), c] = vk[0]
        A[miss & (t > tk[-1]), c] = vk[-1]
    return A


def fill_pca(
    X: Any, variance: float = 0.99, max_iter: int = 200, tol: float = 1e-6
) -> NDArray[np.float64]:
    """Iterative PCA gap filling from the take's own inter-column correlations.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 6, 200)
    >>> X = np.c_[np.sin(t), 2 * np.sin(t), np.cos(t)]
    >>> Xg = X.copy(); Xg[50:90, 1] = np.nan
    >>> bool(np.abs(fill_pca(Xg) - X).max() < 1e-3)
    True
    """
    A = _check(X)
    miss = np.isnan(A)
    if not miss.any():
        return A
    Z = fill_linear(A)
    for _ in range(max_iter):
        mu = Z.mean(axis=0)
        sd = Z.std(axis=0)
        sd = np.where(sd > 1e-12, sd, 1.0)
        N = (Z - mu) / sd
        # components of the (values x values) covariance: cheaper than an SVD of the take
        ev, V = np.linalg.eigh(N.T @ N)
        ev, V = np.clip(ev[::-1], 0.0, None), V[:, ::-1]
        total = ev.sum()
        k = int(np.searchsorted(np.cumsum(ev) / total, variance) + 1) if total > 0 else 1
        Vk = V[:, : min(k, len(ev))]
        R = (N @ Vk) @ Vk.T * sd + mu
        new = R[miss]
        old = Z[miss]
        Z[miss] = new
        scale = max(float(np.sqrt(np.mean(old**2))), 1e-12)
        if float(np.sqrt(np.mean((new - old) ** 2))) <= tol * scale:
            break
    return Z
