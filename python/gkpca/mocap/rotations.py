"""Vectorised rotation helpers (column-vector convention, radians).

All functions broadcast over leading dimensions. ``axes`` strings such as
``"ZYX"`` follow the BVH convention: ``euler_to_matrix(a, "ZYX")`` is
``Rz(a[..., 0]) @ Ry(a[..., 1]) @ Rx(a[..., 2])``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "axis_rotation",
    "euler_to_matrix",
    "matrix_to_euler",
    "swing_rotation",
    "best_rotation",
]

_AXES = {"X": 0, "Y": 1, "Z": 2}


def axis_rotation(axis: str, angle: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices about one coordinate axis.

    Parameters
    ----------
    axis : {"X", "Y", "Z"}
    angle : array_like
        Angles in radians, any shape ``S``.

    Returns
    -------
    ndarray, shape ``S + (3, 3)``

    Examples
    --------
    >>> import numpy as np
    >>> np.round(axis_rotation("Z", np.pi / 2) @ [1.0, 0.0, 0.0], 12) + 0.0
    array([0., 1., 0.])
    """
    a = np.asarray(angle, dtype=np.float64)
    i = _AXES[axis.upper()]
    j, k = (i + 1) % 3, (i + 2) % 3
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., j, k] = -s
    out[..., k, j] = s
    return out


def euler_to_matrix(angles: ArrayLike, axes: str) -> NDArray[np.float64]:
    """Compose rotations about ``axes`` in the listed order (BVH semantics).

    Parameters
    ----------
    angles : array_like, shape ``S + (len(axes),)``
        Radians.
    axes : str
        Axis letters, e.g. ``"ZYX"``; any length (repeats allowed).

    Returns
    -------
    ndarray, shape ``S + (3, 3)``
        ``R[axes[0]](angles[..., 0]) @ R[axes[1]](angles[..., 1]) @ ...``

    Examples
    --------
    >>> import numpy as np
    >>> R = euler_to_matrix([0.3, -0.2, 0.1], "ZYX")
    >>> bool(np.allclose(R @ R.T, np.eye(3)))
    True
    """
    a = np.asarray(angles, dtype=np.float64)
    if a.shape[-1:] != (len(axes),):
        raise ValueError(f"angles last dimension must be {len(axes)}, got shape {a.shape}")
    out = np.broadcast_to(np.eye(3), a.shape[:-1] + (3, 3)).copy()
    for n, ax in enumerate(axes):
        out = out @ axis_rotation(ax, a[..., n])
    return out


def matrix_to_euler(matrix: ArrayLike, axes: str) -> NDArray[np.float64]:
    """Decompose rotation matrices into three Tait-Bryan angles.

    Inverse of :func:`euler_to_matrix` for three distinct axes; the middle
    angle lies in ``[-pi/2, pi/2]``. At gimbal lock the last angle is 0.

    Parameters
    ----------
    matrix : array_like, shape ``S + (3, 3)``
    axes : str
        Three distinct axis letters, e.g. ``"ZYX"``.

    Returns
    -------
    ndarray, shape ``S + (3,)``
        Radians.

    Examples
    --------
    >>> import numpy as np
    >>> a = np.array([0.4, -0.3, 1.2])
    >>> bool(np.allclose(matrix_to_euler(euler_to_matrix(a, "XZY"), "XZY"), a))
    True
    """
    R = np.asarray(matrix, dtype=np.float64)
    up = axes.upper()
    if len(up) != 3 or sorted(up) != ["X", "Y", "Z"]:
        raise ValueError(f"axes must be a permutation of XYZ, got {axes!r}")
    i, j, k = (_AXES[c] for c in up)
    s = 1.0 if (j - i) % 3 == 1 else -1.0
    r_ik = np.clip(s * R[..., i, k], -1.0, 1.0)
    cb = np.hypot(R[..., i, i], R[..., i, j])
    b = np.arctan2(r_ik, cb)
    regular = cb > 1e-9
    a = np.where(
        regular,
        np.arctan2(-s * R[..., j, k], R[..., k, k]),
        np.arctan2(s * R[..., k, j], R[..., j, j]),
    )
    c = np.where(regular, np.arctan2(-s * R[..., i, j], R[..., i, i]), 0.0)
    return np.stack([a, b, c], axis=-1)


def swing_rotation(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Smallest rotation turning direction ``a`` into direction ``b``.

    Parameters
    ----------
    a, b : array_like, shape ``S + (3,)``
        Non-zero vectors (need not be unit). Where either is zero, the
        identity is returned. For opposite vectors a half turn about an axis
        perpendicular to ``a`` is returned.

    Returns
    -------
    ndarray, shape ``S + (3, 3)``

    Examples
    --------
    >>> import numpy as np
    >>> R = swing_rotation([1.0, 0, 0], [0, 0, 2.0])
    >>> np.round(R @ [1.0, 0, 0], 12) + 0.0
    array([0., 0., 1.])
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a, b = np.broadcast_arrays(a, b)
    na = np.linalg.norm(a, axis=-1, keepdims=True)
    nb = np.linalg.norm(b, axis=-1, keepdims=True)
    ok = (na[..., 0] > 0) & (nb[..., 0] > 0)
    ua = np.where(na > 0, a / np.where(na > 0, na, 1.0), 0.0)
    ub = np.where(nb > 0, b / np.where(nb > 0, nb, 1.0), 0.0)
    v = np.cross(ua, ub)
    c = np.sum(ua * ub, axis=-1)
    # Rodrigues with the half-angle-free form R = I + [v] + [v]^2 / (1 + c).
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2] = -v[..., 2], v[..., 1]
    K[..., 1, 0], K[..., 1, 2] = v[..., 2], -v[..., 0]
    K[..., 2, 0], K[..., 2, 1] = -v[..., 1], v[..., 0]
    eye = np.broadcast_to(np.eye(3), K.shape)
    near_opposite = c < -1.0 + 1e-9
    denom = np.where(near_opposite, 1.0, 1.0 + c)[..., None, None]
    R = eye + K + (K @ K) / denom
    if np.any(near_opposite & ok):
        # Half turn about an axis perpendicular to ua.
        helper = np.where(
            (np.abs(ua[..., 0]) < 0.9)[..., None], np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
        )
        axis = np.cross(ua, helper)
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        half = 2.0 * axis[..., :, None] * axis[..., None, :] - eye
        R = np.where(near_opposite[..., None, None], half, R)
    return np.where(ok[..., None, None], R, eye)


def best_rotation(source: ArrayLike, target: ArrayLike) -> NDArray[np.float64]:
    """Least-squares rotation ``Q`` minimising ``sum ||Q @ s_i - t_i||^2`` (Kabsch).

    Parameters
    ----------
    source, target : array_like, shape ``S + (m, 3)``
        Corresponding vectors (``m >= 2``, not all collinear, for a unique answer).

    Returns
    -------
    ndarray, shape ``S + (3, 3)``
        Proper rotations (determinant +1).

    Examples
    --------
    >>> import numpy as np
    >>> Q = euler_to_matrix([0.1, 0.2, 0.3], "XYZ")
    >>> src = np.eye(3)[:2]
    >>> bool(np.allclose(best_rotation(src, src @ Q.T), Q))
    True
    """
    s = np.asarray(source, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    M = np.einsum("...mi,...mj->...ij", t, s)
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    D = np.broadcast_to(np.eye(3), M.shape).copy()
    D[..., 2, 2] = d
    return U @ D @ Vt
