"""Error measures mocap users read: joint position error, jitter, bone-length error.

Every function takes two motions to compare (``A``, e.g. de-noised, against
``B``, e.g. clean) in one of three forms:

* :class:`~gkpca.mocap.Motion` objects: joint positions are taken relative to
  the body's root, in the root's axes (what the pose vectors describe; the
  root trajectory, which the de-noisers do not change, is left out). Pass
  ``world=True`` for world positions instead.
* pose vectors (``frames x 3K`` arrays, as :attr:`Motion.poses`) together with
  ``layout=motion``, any motion with that pose layout: they are turned into
  root-relative joint positions by summing the bone vectors down the tree.
* joint positions as arrays, ``frames x joints x 3`` (or ``frames x 3J``
  without ``layout``).

Lengths are in the file's units (``units="file"``, the default) or in
millimetres (``units="mm"``) when the unit is known: :attr:`Motion.unit_mm`
(cgspeed CMU BVH and ASF/AMC: 56.44 mm, Bandai-Namco: 10 mm, see
``docs/mocap.md``) or the ``unit_mm`` argument.

Examples
--------
>>> from gkpca import metrics
>>> from gkpca.mocap import procedural
>>> clean = procedural.walking(n_frames=50, seed=0)
>>> noisy = clean.with_poses(clean.poses + 0.1)
>>> metrics.joint_errors(noisy, clean).shape
(50, 37)
>>> round(metrics.mpjpe(clean, clean), 12)
0.0
>>> metrics.mpjpe(noisy, clean, units="mm") > metrics.mpjpe(noisy, clean)
True
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from .mocap import Motion

__all__ = [
    "joint_positions",
    "joint_errors",
    "mpjpe",
    "accelerations",
    "mean_acceleration",
    "acceleration_errors",
    "acceleration_error",
    "bone_lengths",
    "bone_length_errors",
    "bone_length_error",
    "summary",
]

Units = Literal["file", "mm"]


def _is_motion(x: Any) -> bool:
    return hasattr(x, "skeleton") and hasattr(x, "poses") and hasattr(x, "pose_positions")


def joint_positions(
    A: Motion | ArrayLike, *, layout: Motion | None = None, world: bool = False
) -> NDArray[np.float64]:
    """Joint positions of ``A`` as ``frames x joints x 3`` (see the module notes).

    Parameters
    ----------
    A : Motion or array_like
        A motion, pose vectors (with ``layout``) or joint positions.
    layout : Motion, optional
        A motion whose pose layout the rows of ``A`` follow (pose vectors in).
    world : bool
        For motions: world positions of every node instead of root-relative ones.

    Returns
    -------
    ndarray, shape (frames, joints, 3)

    Examples
    --------
    >>> from gkpca.mocap import procedural
    >>> m = procedural.walking(n_frames=3)
    >>> bool(np.allclose(joint_positions(m.poses, layout=m), joint_positions(m)))
    True
    """
    if _is_motion(A):
        m: Any = A
        return np.asarray(m.positions if world else m.pose_positions(), dtype=np.float64)
    X = np.asarray(A, dtype=np.float64)
    if layout is not None:
        if world:
            raise ValueError("world=True needs Motion inputs, not pose vectors")
        if X.ndim != 2:
            raise ValueError(f"pose vectors must be a 2-D array (frames x values), got {X.shape}")
        return np.asarray(layout.pose_positions(X), dtype=np.float64)
    if X.ndim == 2:
        if X.shape[1] % 3:
            raise ValueError(f"a frames x 3J array needs a multiple of 3 columns, got {X.shape}")
        X = X.reshape(len(X), -1, 3)
    if X.ndim != 3 or X.shape[2] != 3:
        raise ValueError(f"joint positions must be frames x joints x 3, got shape {X.shape}")
    return X


def _unit_factor(units: Units, unit_mm: float | None, *sources: Any) -> float:
    if units == "file":
        return 1.0
    if units != "mm":
        raise ValueError(f"units must be 'file' or 'mm', got {units!r}")
    if unit_mm is None:
        for s in sources:
            u = getattr(s, "unit_mm", None) if _is_motion(s) else None
            if u is not None:
                unit_mm = float(u)
                break
    if unit_mm is None:
        raise ValueError(
            "units='mm' needs a known length unit: pass unit_mm= (millimetres per file unit)"
        )
    if not (np.isfinite(unit_mm) and unit_mm > 0):
        raise ValueError(f"unit_mm must be positive, got {unit_mm!r}")
    return float(unit_mm)


def _pair(
    A: Any, B: Any, layout: Motion | None, world: bool
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    PA = joint_positions(A, layout=layout, world=world)
    PB = joint_positions(B, layout=layout, world=world)
    if PA.shape != PB.shape:
        raise ValueError(f"the motions differ in shape: {PA.shape} against {PB.shape}")
    if not (np.all(np.isfinite(PA)) and np.all(np.isfinite(PB))):
        raise ValueError("joint positions contain NaN or infinite values")
    return PA, PB


def joint_errors(
    A: Motion | ArrayLike,
    B: Motion | ArrayLike,
    *,
    layout: Motion | None = None,
    world: bool = False,
    units: Units = "file",
    unit_mm: float | None = None,
) -> NDArray[np.float64]:
    """Euclidean distance between corresponding joints, per frame and joint.

    Parameters
    ----------
    A, B : Motion or array_like
        The motions to compare (module notes), same number of frames and joints.
    layout : Motion, optional
        Pose layout when ``A`` and ``B`` are pose vectors.
    world : bool
        Motions: compare world positions (trajectory included).
    units : {"file", "mm"}
    unit_mm : float, optional
        Millimetres per file unit (default: the motions' :attr:`~Motion.unit_mm`).

    Returns
    -------
    ndarray, shape (frames, joints)

    Examples
    --------
    >>> A = np.zeros((2, 2, 3)); B = np.zeros((2, 2, 3)); B[1, 0] = [3.0, 4.0, 0.0]
    >>> joint_errors(A, B)
    array([[0., 0.],
           [5., 0.]])
    >>> joint_errors(A, B, units="mm", unit_mm=10.0)[1, 0]
    np.float64(50.0)
    """
    PA, PB = _pair(A, B, layout, world)
    f = _unit_factor(units, unit_mm, A, B, layout)
    return np.asarray(np.linalg.norm(PA - PB, axis=2) * f)


def mpjpe(
    A: Motion | ArrayLike,
    B: Motion | ArrayLike,
    *,
    layout: Motion | None = None,
    world: bool = False,
    units: Units = "file",
    unit_mm: float | None = None,
) -> float:
    """Mean per-joint position error: the mean of :func:`joint_errors`.

    Examples
    --------
    >>> A = np.zeros((1, 2, 3)); B = np.ones((1, 2, 3))
    >>> round(mpjpe(A, B), 6)
    1.732051
    """
    return float(
        np.mean(joint_errors(A, B, layout=layout, world=world, units=units, unit_mm=unit_mm))
    )


def _second_difference(P: NDArray[np.float64], fps: float) -> NDArray[np.float64]:
    if len(P) < 3:
        raise ValueError(f"accelerations need at least 3 frames, got {len(P)}")
    return (P[2:] - 2.0 * P[1:-1] + P[:-2]) * (fps * fps)


def _fps(fps: float | None, *sources: Any) -> float:
    if fps is None:
        for s in sources:
            if _is_motion(s):
                fps = float(s.fps)
                break
    if fps is None:
        raise ValueError("fps is needed for arrays (frames per second)")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps!r}")
    return float(fps)


def accelerations(
    A: Motion | ArrayLike,
    fps: float | None = None,
    *,
    layout: Motion | None = None,
    world: bool = False,
    units: Units = "file",
    unit_mm: float | None = None,
) -> NDArray[np.float64]:
    """Acceleration magnitude of every joint, by second differences: shape (frames - 2, joints).

    ``|p[t+1] - 2 p[t] + p[t-1]| * fps**2``, in length units per second squared.

    Examples
    --------
    >>> t = np.arange(5.0)
    >>> P = np.zeros((5, 1, 3)); P[:, 0, 0] = 0.5 * t**2  # constant acceleration 1 per frame^2
    >>> accelerations(P, fps=10.0).ravel()
    array([100., 100., 100.])
    """
    P = joint_positions(A, layout=layout, world=world)
    f = _unit_factor(units, unit_mm, A, layout)
    return np.asarray(np.linalg.norm(_second_difference(P, _fps(fps, A, layout)), axis=2) * f)


def mean_acceleration(
    A: Motion | ArrayLike,
    fps: float | None = None,
    *,
    layout: Motion | None = None,
    world: bool = False,
    units: Units = "file",
    unit_mm: float | None = None,
) -> float:
    """Mean joint acceleration magnitude of one motion (its jitter), see :func:`accelerations`.

    Examples
    --------
    >>> P = np.zeros((4, 2, 3))
    >>> mean_acceleration(P, fps=30.0)
    0.0
    """
    return float(
        np.mean(accelerations(A, fps, layout=layout, world=world, units=units, unit_mm=unit_mm))
    )


def acceleration_errors(
    A: Motion | ArrayLike,
    B: Motion | ArrayLike,
    fps: float | None = None,
    *,
    layout: Motion | None = None,
    world: bool = False,
    units: Units = "file",
    unit_mm: float | None = None,
) -> NDArray[np.float64]:
    """Acceleration error per frame and joint: ``|acc_A - acc_B|``, shape (frames - 2, joints).

    The accelerations are second differences times ``fps**2`` (``fps`` defaults to
    the motions'), so this is the jitter one motion has and the other has not.

    Examples
    --------
    >>> P = np.zeros((4, 1, 3)); Q = P.copy(); Q[1, 0, 1] = 1.0
    >>> acceleration_errors(Q, P, fps=1.0).ravel()
    array([2., 1.])
    """
    PA, PB = _pair(A, B, layout, world)
    f = _unit_factor(units, unit_mm, A, B, layout)
    r = _fps(fps, A, B, layout)
    return np.asarray(np.linalg.norm(_second_difference(PA - PB, r), axis=2) * f)


def acceleration_error(
    A: Motion | ArrayLike,
    B: Motion | ArrayLike,
    fps: float | None = None,
    *,
    layout: Motion | None = None,
    world: bool = False,
    units: Units = "file",
    unit_mm: float | None = None,
) -> float:
    """Mean acceleration error (jitter), the mean of :func:`acceleration_errors`.

    Examples
    --------
    >>> P = np.zeros((4, 1, 3)); Q = P.copy(); Q[1, 0, 1] = 1.0
    >>> acceleration_error(Q, P, fps=2.0)
    6.0
    """
    return float(
        np.mean(
            acceleration_errors(A, B, fps, layout=layout, world=world, units=units, unit_mm=unit_mm)
        )
    )


def bone_lengths(
    A: Motion | ArrayLike, *, units: Units = "file", unit_mm: float | None = None
) -> NDArray[np.float64]:
    """Bone lengths per frame, shape (frames, bones): the norms of the pose vector's 3-blocks.

    Parameters
    ----------
    A : Motion or array_like
        A motion (its :attr:`~Motion.poses`) or pose vectors ``frames x 3K``.

    Examples
    --------
    >>> bone_lengths([[3.0, 4.0, 0.0, 0.0, 0.0, 2.0]])
    array([[5., 2.]])
    """
    X = np.asarray(A.poses if _is_motion(A) else A, dtype=np.float64)  # type: ignore[union-attr]
    if X.ndim != 2 or X.shape[1] % 3:
        raise ValueError(f"pose vectors must be frames x 3K, got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError("pose vectors contain NaN or infinite values")
    f = _unit_factor(units, unit_mm, A)
    return np.asarray(np.linalg.norm(X.reshape(len(X), -1, 3), axis=2) * f)


def bone_length_errors(
    A: Motion | ArrayLike,
    B: Motion | ArrayLike,
    *,
    units: Units = "file",
    unit_mm: float | None = None,
) -> NDArray[np.float64]:
    """Absolute bone-length difference per frame and bone, shape (frames, bones).

    Examples
    --------
    >>> bone_length_errors([[3.0, 4.0, 0.0]], [[0.0, 0.0, 4.0]])
    array([[1.]])
    """
    f = _unit_factor(units, unit_mm, A, B)
    LA, LB = bone_lengths(A), bone_lengths(B)
    if LA.shape != LB.shape:
        raise ValueError(f"the motions differ in shape: {LA.shape} against {LB.shape}")
    return np.asarray(np.abs(LA - LB) * f)


def bone_length_error(
    A: Motion | ArrayLike,
    B: Motion | ArrayLike,
    *,
    units: Units = "file",
    unit_mm: float | None = None,
) -> NDArray[np.float64]:
    """Mean absolute bone-length difference of every bone over frames, shape (bones,).

    ``.mean()`` of the result is one number for the whole skeleton.

    Examples
    --------
    >>> bone_length_error([[3.0, 4.0, 0.0], [0.0, 0.0, 6.0]], [[0.0, 0.0, 4.0], [0.0, 0.0, 4.0]])
    array([1.5])
    """
    return np.asarray(np.mean(bone_length_errors(A, B, units=units, unit_mm=unit_mm), axis=0))


def summary(
    A: Motion | ArrayLike,
    B: Motion | ArrayLike,
    fps: float | None = None,
    *,
    layout: Motion | None = None,
    unit_mm: float | None = None,
) -> dict[str, float]:
    """Every metric of ``A`` against ``B`` as one dict of floats (file units, and mm when known).

    Keys: ``mpjpe``, ``max_joint_error``, ``acceleration_error``,
    ``mean_acceleration`` (of ``A``), ``reference_acceleration`` (of ``B``),
    ``bone_length_error`` (mean over bones) and, when the unit is known,
    ``mpjpe_mm``, ``acceleration_error_mm`` and ``bone_length_error_mm``.
    Acceleration entries need 3 frames and ``fps`` (or motions) and are left
    out otherwise; bone lengths need motions or pose vectors (``layout``).

    Examples
    --------
    >>> from gkpca.mocap import procedural
    >>> m = procedural.walking(n_frames=10)
    >>> s = summary(m, m)
    >>> s["mpjpe"], s["mpjpe_mm"], s["bone_length_error"]
    (0.0, 0.0, 0.0)
    """
    E = joint_errors(A, B, layout=layout)
    out = {"mpjpe": float(E.mean()), "max_joint_error": float(E.max())}
    rate: float | None
    try:
        rate = _fps(fps, A, B, layout)
    except ValueError:
        rate = None
    if rate is not None and len(E) >= 3:
        out["acceleration_error"] = acceleration_error(A, B, rate, layout=layout)
        out["mean_acceleration"] = mean_acceleration(A, rate, layout=layout)
        out["reference_acceleration"] = mean_acceleration(B, rate, layout=layout)
    has_bones = layout is not None or (_is_motion(A) and _is_motion(B))
    if has_bones:
        out["bone_length_error"] = float(bone_length_errors(A, B).mean())
    try:
        mm = _unit_factor("mm", unit_mm, A, B, layout)
    except ValueError:
        return out
    for key in ("mpjpe", "acceleration_error", "bone_length_error"):
        if key in out:
            out[f"{key}_mm"] = out[key] * mm
    return out
