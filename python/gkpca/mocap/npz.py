"""The ``.npz`` take: a pose matrix that may have gaps (NaN), with its mask and frame time.

BVH cannot hold a missing joint, so a take with gaps (or a de-noised take with the record of
what was filled) is written as a NumPy ``.npz`` archive with these arrays:

==================  ==========================  =============================================
key                 shape / type                meaning
==================  ==========================  =============================================
``poses``           (frames, values) float64    pose vectors, NaN where missing
``mask``            (frames, values) bool       True where missing in the source (a take
                                                with gaps), or filled (a de-noised take)
``frame_time``      () float64                  seconds per frame (> 0)
``joint_names``     (values / 3,) str           the node of each 3-block of the pose vector
``columns``         (values,) str               column names (``"<joint>.x"``, ...)
``format``          () str                      ``"gkpca-take"``
``version``         () int64                    1
``meta``            () str                      JSON object: what made the file (noise
                                                model, parameters, seed, ...), may be ``{}``
``outliers``        (frames, values) bool       optional: flagged or injected spikes
==================  ==========================  =============================================

Every NaN of ``poses`` must be True in ``mask``. Files are written atomically and read with
``allow_pickle=False``; a file that is not such an archive, misses a key or has a wrong shape
raises :class:`~gkpca.mocap.MocapFormatError` naming the file and the key.

Examples
--------
>>> import numpy as np, tempfile, pathlib
>>> p = pathlib.Path(tempfile.mkdtemp()) / "take.npz"
>>> X = np.arange(12.0).reshape(2, 6); X[1, :3] = np.nan
>>> save_npz(p, X, frame_time=1 / 120, joint_names=["hip", "knee"])
>>> t = load_npz(p)
>>> int(t.mask.sum()), t.fps, t.joint_names
(3, 120.0, ['hip', 'knee'])
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import MocapFormatError

__all__ = ["PoseTake", "save_npz", "load_npz", "FORMAT", "VERSION"]

FORMAT = "gkpca-take"
VERSION = 1


@dataclass(frozen=True)
class PoseTake:
    """A pose matrix with its mask, frame time and names (what an ``.npz`` take holds).

    It has the parts of :class:`~gkpca.mocap.Motion` the command line uses (``poses``,
    ``pose_columns``, ``frame_time``, ``fps``, ``n_frames``, ``with_poses``) but no skeleton:
    it cannot be written as BVH.

    Attributes
    ----------
    poses : ndarray (frames, values), NaN where missing
    mask : ndarray of bool (frames, values)
    frame_time : float
    joint_names : list of str
    columns : list of str
    name : str
        Where it was read from.
    meta : dict
    outliers : ndarray of bool or None
    """

    poses: NDArray[np.float64]
    mask: NDArray[np.bool_]
    frame_time: float
    joint_names: list[str]
    columns: list[str]
    name: str = ""
    meta: dict[str, Any] = field(default_factory=dict)
    outliers: NDArray[np.bool_] | None = None

    @property
    def fps(self) -> float:
        """Frames per second, ``1 / frame_time``."""
        return 1.0 / self.frame_time

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.poses.shape[0])

    @property
    def pose_columns(self) -> list[str]:
        """Column names (as :attr:`gkpca.mocap.Motion.pose_columns`)."""
        return list(self.columns)

    @property
    def n_missing(self) -> int:
        """Number of missing (NaN) coordinates."""
        return int(np.isnan(self.poses).sum())

    def with_poses(
        self,
        poses: ArrayLike,
        twist: str = "original",
        *,
        mask: ArrayLike | None = None,
        meta: dict[str, Any] | None = None,
        outliers: ArrayLike | None = None,
    ) -> PoseTake:
        """The same take with other poses (``twist`` is accepted for :class:`Motion`'s
        signature and ignored: there are no rotations). ``mask`` defaults to this take's mask
        together with the new poses' NaN."""
        P = np.array(poses, dtype=np.float64)
        if P.shape != self.poses.shape:
            raise ValueError(f"poses must have shape {self.poses.shape}, got {P.shape}")
        M = self.mask | np.isnan(P) if mask is None else np.asarray(mask, dtype=bool)
        return replace(
            self,
            poses=P,
            mask=M,
            meta=self.meta if meta is None else meta,
            outliers=self.outliers if outliers is None else np.asarray(outliers, dtype=bool),
        )

    def with_reference_frame(self) -> PoseTake:
        """This take (an ``.npz`` take has no reference frame)."""
        return self

    def reference_frame_summary(self) -> str:
        """What :meth:`gkpca.mocap.Motion.reference_frame_summary` says, for an npz take."""
        return "none (an .npz take has no reference frame)"

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write as ``.npz`` (:func:`save_npz`); other suffixes are refused."""
        if Path(path).suffix.lower() != ".npz":
            raise ValueError(
                f"cannot write {Path(path).name!r}: an .npz take has no skeleton; write .npz, "
                ".npy or .csv"
            )
        save_npz(
            path,
            self.poses,
            mask=self.mask,
            frame_time=self.frame_time,
            joint_names=self.joint_names,
            columns=self.columns,
            meta=self.meta,
            outliers=self.outliers,
        )


def _names(values: Any, n: int, what: str, default: list[str]) -> list[str]:
    if values is None:
        return default
    out = [str(v) for v in values]
    if len(out) != n:
        raise ValueError(f"{what} must have {n} entries, got {len(out)}")
    return out


def save_npz(
    path: str | os.PathLike[str],
    poses: ArrayLike,
    mask: ArrayLike | None = None,
    frame_time: float = 1 / 120,
    joint_names: Any = None,
    *,
    columns: Any = None,
    meta: dict[str, Any] | None = None,
    outliers: ArrayLike | None = None,
) -> None:
    """Write a take (poses with NaN where missing) as an ``.npz`` archive, atomically.

    Parameters
    ----------
    path : path ending in ``.npz``
    poses : array (frames, values), values a multiple of 3; NaN where missing
    mask : array of bool or None
        True where missing (or filled); None: ``isnan(poses)``. Must cover every NaN.
    frame_time : float
        Seconds per frame (> 0).
    joint_names : sequence of str or None
        One per 3-block; None: ``"joint0"``, ``"joint1"``, ...
    columns : sequence of str or None
        One per value; None: ``"<joint>.x"``, ``"<joint>.y"``, ``"<joint>.z"``.
    meta : dict or None
        JSON-serialisable record (noise model, seed, ...).
    outliers : array of bool or None
        Optional second mask (spikes).

    Raises
    ------
    ValueError
        Wrong shapes, a NaN outside the mask, a bad frame time or suffix.
    """
    from .._fsutil import save_atomic

    out = Path(path)
    if out.suffix.lower() != ".npz":
        raise ValueError(f"save_npz writes .npz files, got {out.name!r}")
    P = np.array(poses, dtype=np.float64)
    if P.ndim != 2 or P.shape[0] < 1 or P.shape[1] < 1 or P.shape[1] % 3:
        raise ValueError(
            f"poses must be 2-D (frames x values, values a multiple of 3), got shape {P.shape}"
        )
    if np.isinf(P).any():
        r, c = np.argwhere(np.isinf(P))[0]
        raise ValueError(f"poses has an infinite value at row {r}, column {c}")
    M = np.isnan(P) if mask is None else np.asarray(mask)
    if M.shape != P.shape:
        raise ValueError(f"mask must have the poses' shape {P.shape}, got {M.shape}")
    if M.dtype != bool:
        raise ValueError(f"mask must be boolean, got {M.dtype}")
    hole = np.isnan(P) & ~M
    if hole.any():
        r, c = np.argwhere(hole)[0]
        raise ValueError(f"poses is NaN at row {r}, column {c} but mask is False there")
    ft = float(frame_time)
    if not (np.isfinite(ft) and ft > 0):
        raise ValueError(f"frame_time must be a positive number of seconds, got {frame_time!r}")
    nj = P.shape[1] // 3
    joints = _names(joint_names, nj, "joint_names", [f"joint{j}" for j in range(nj)])
    cols = _names(columns, P.shape[1], "columns", [f"{j}.{c}" for j in joints for c in "xyz"])
    arrays: dict[str, Any] = {
        "poses": P,
        "mask": M.astype(bool),
        "frame_time": np.float64(ft),
        "joint_names": np.array(joints, dtype=str),
        "columns": np.array(cols, dtype=str),
        "format": np.array(FORMAT),
        "version": np.int64(VERSION),
        "meta": np.array(json.dumps(meta or {}, sort_keys=True, default=_json_default)),
    }
    if outliers is not None:
        flags = np.asarray(outliers)
        if flags.shape != P.shape or flags.dtype != bool:
            raise ValueError(f"outliers must be a boolean array of shape {P.shape}")
        arrays["outliers"] = flags

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    save_atomic(write, out)


def _json_default(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"{type(v).__name__} is not JSON serialisable")


_REQUIRED = ("poses", "mask", "frame_time", "joint_names")


def load_npz(path: str | os.PathLike[str]) -> PoseTake:
    """Read an ``.npz`` take written by :func:`save_npz` (or by hand with the same keys;
    ``columns``, ``meta``, ``format`` and ``version`` are optional).

    Raises
    ------
    MocapFormatError
        The file is missing, not an npz archive, lacks a key, or has a wrong shape, dtype or
        value; the message names the file and the key.
    """
    p = Path(path)
    if not p.is_file():
        raise MocapFormatError(p, None, "no such file")
    if not zipfile.is_zipfile(p):
        raise MocapFormatError(p, None, "not an .npz archive (not a zip file)")
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise MocapFormatError(p, None, f"not an .npz archive ({exc})") from None
    except ValueError as exc:  # object arrays (pickles) are refused
        raise MocapFormatError(p, None, f"unreadable array in the archive ({exc})") from None
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise MocapFormatError(
            p,
            None,
            f"missing key {missing[0]!r} (an .npz take needs {', '.join(_REQUIRED)}; it has "
            f"{', '.join(sorted(data)) or 'nothing'})",
        )
    if "format" in data and str(data["format"]) != FORMAT:
        raise MocapFormatError(p, None, f"format is {str(data['format'])!r}, not {FORMAT!r}")
    if "version" in data:
        v = data["version"]
        if v.shape != () or v.dtype.kind not in "iu" or int(v) > VERSION:
            raise MocapFormatError(p, None, f"unsupported version {v!r} (this gkpca reads 1)")
    P = data["poses"]
    if P.ndim != 2 or P.dtype.kind != "f" or P.shape[0] < 1 or P.shape[1] < 3 or P.shape[1] % 3:
        raise MocapFormatError(
            p,
            None,
            f"key 'poses' must be a float (frames x values) array with values a multiple of 3, "
            f"got {P.dtype} of shape {P.shape}",
        )
    P = P.astype(np.float64)
    if np.isinf(P).any():
        r, c = np.argwhere(np.isinf(P))[0]
        raise MocapFormatError(p, None, f"key 'poses' is infinite at row {r}, column {c}")
    M = data["mask"]
    if M.shape != P.shape or M.dtype != bool:
        raise MocapFormatError(
            p, None, f"key 'mask' must be boolean of shape {P.shape}, got {M.dtype} {M.shape}"
        )
    hole = np.isnan(P) & ~M
    if hole.any():
        r, c = np.argwhere(hole)[0]
        raise MocapFormatError(
            p, None, f"key 'poses' is NaN at row {r}, column {c} where 'mask' is False"
        )
    ft = data["frame_time"]
    if ft.shape != () or ft.dtype.kind not in "fiu" or not (np.isfinite(ft) and float(ft) > 0):
        raise MocapFormatError(
            p, None, f"key 'frame_time' must be one positive number of seconds, got {ft!r}"
        )
    nj = P.shape[1] // 3
    names = data["joint_names"]
    if names.dtype.kind != "U" or names.shape != (nj,):
        raise MocapFormatError(
            p,
            None,
            f"key 'joint_names' must be {nj} strings (one per 3 values), got {names.dtype} "
            f"{names.shape}",
        )
    joints = [str(s) for s in names]
    if "columns" in data:
        c = data["columns"]
        if c.dtype.kind != "U" or c.shape != (P.shape[1],):
            raise MocapFormatError(
                p, None, f"key 'columns' must be {P.shape[1]} strings, got {c.dtype} {c.shape}"
            )
        cols = [str(s) for s in c]
    else:
        cols = [f"{j}.{a}" for j in joints for a in "xyz"]
    meta: dict[str, Any] = {}
    if "meta" in data:
        try:
            meta = json.loads(str(data["meta"]))
        except json.JSONDecodeError as exc:
            raise MocapFormatError(p, None, f"key 'meta' is not JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise MocapFormatError(p, None, "key 'meta' must be a JSON object")
    outl = None
    if "outliers" in data:
        outl = data["outliers"]
        if outl.shape != P.shape or outl.dtype != bool:
            raise MocapFormatError(p, None, f"key 'outliers' must be boolean of shape {P.shape}")
    return PoseTake(P, M.copy(), float(ft), joints, cols, str(p), meta, outl)


def take_of(motion: Any) -> PoseTake:
    """A :class:`~gkpca.mocap.Motion` (or a :class:`PoseTake`) as a take: its poses, frame
    time and pose-block names, nothing missing."""
    if isinstance(motion, PoseTake):
        return motion
    P = np.array(motion.poses, dtype=np.float64)
    names = motion.skeleton.names
    return PoseTake(
        P,
        np.zeros(P.shape, dtype=bool),
        float(motion.frame_time),
        [names[i] for i in motion.pose_nodes],
        list(motion.pose_columns),
        str(motion.name),
        {"source": str(motion.name)},
    )
