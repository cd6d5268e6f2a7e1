"""C3D marker data as a pose matrix (optional extra ``gkpca[c3d]``: the ``c3d`` package).

A C3D file holds *marker* positions in the lab frame, not a skeleton. :func:`load_c3d` maps
them to a pose matrix the de-noisers can work on: one 3-block per marker, the marker's
position **relative to a root point** (the mean of a user-given set of root markers, e.g. the
four pelvis markers), in the lab axes and the file's unit (times ``scale``). Missing markers
(a negative residual, the C3D convention, or a non-finite value) become NaN, with the mask;
a frame where a root marker is missing has every marker missing. See ``docs/mocap.md``,
section "C3D marker data", for what is and is not supported.

Examples
--------
>>> take = load_c3d("walk.c3d", root=["LASI", "RASI", "LPSI", "RPSI"])  # doctest: +SKIP
>>> take.poses.shape  # frames x 3 * markers  # doctest: +SKIP
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import MocapFormatError
from .npz import PoseTake

__all__ = ["load_c3d", "read_c3d_markers"]


def _reader_module() -> Any:
    try:
        import c3d
    except ImportError:
        raise ImportError(
            "reading C3D needs the optional extra: pip install 'gkpca[c3d]' (the c3d package)"
        ) from None
    return c3d


def read_c3d_markers(
    path: str | os.PathLike[str],
) -> tuple[np.ndarray, list[str], float, str]:
    """The raw markers of a C3D file: ``(points, labels, rate, unit)``, ``points`` of shape
    (frames, markers, 3) in the file's unit with NaN where a marker is invalid.

    Raises
    ------
    ImportError
        Without the ``c3d`` package (``pip install 'gkpca[c3d]'``).
    MocapFormatError
        The file is missing or not a readable C3D file (the message names it).
    """
    c3d = _reader_module()
    p = Path(path)
    if not p.is_file():
        raise MocapFormatError(p, None, "no such file")
    frames: list[np.ndarray] = []
    try:
        with open(p, "rb") as fh, warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "No analog data found in file."
            r = c3d.Reader(fh)
            labels = [str(s).strip() for s in r.point_labels]
            rate = float(r.point_rate)
            units = r.get("POINT:UNITS")
            unit = units.string_value.strip() if units is not None else ""
            for _, pts, _ in r.read_frames():
                P = np.array(pts[:, :3], dtype=np.float64)
                bad = (pts[:, 3] < 0) | ~np.all(np.isfinite(P), axis=1)
                P[bad] = np.nan
                frames.append(P)
    except MocapFormatError:
        raise
    except Exception as exc:  # the reader raises assorted errors on bad files
        reason = f"not a readable C3D file ({type(exc).__name__}: {exc})"
        raise MocapFormatError(p, None, reason) from None
    if not frames:
        raise MocapFormatError(p, None, "the file has no frames")
    points = np.stack(frames)
    if points.shape[1] == 0:
        raise MocapFormatError(p, None, "the file has no markers")
    if len(labels) != points.shape[1]:
        labels = [f"marker{i}" for i in range(points.shape[1])]
    if not (np.isfinite(rate) and rate > 0):
        raise MocapFormatError(p, None, f"bad point rate {rate!r}")
    return points, labels, rate, unit


def load_c3d(
    path: str | os.PathLike[str],
    root: Sequence[str] | None = None,
    *,
    markers: Sequence[str] | None = None,
    scale: float = 1.0,
) -> PoseTake:
    """Read C3D markers as a pose matrix relative to a root point.

    Parameters
    ----------
    path : a ``.c3d`` file
    root : sequence of str or None
        Labels of the markers whose mean is the root point subtracted from every marker (e.g.
        the pelvis markers). None: no root (absolute lab positions; the trajectory stays in
        the poses, which a model trained on other takes rarely wants).
    markers : sequence of str or None
        The markers to keep, in this order (the pose layout; a model needs the same list).
        None: every marker in file order.
    scale : float
        Multiplies the positions (e.g. 0.001 for millimetres to metres).

    Returns
    -------
    PoseTake
        ``poses`` of shape (frames, 3 * markers) with NaN where missing, ``mask`` (True where
        missing), ``joint_names`` = the marker labels, ``frame_time`` = 1 / point rate,
        ``meta`` with the source, unit, root markers and scale.

    Raises
    ------
    ImportError
        Without the optional extra.
    MocapFormatError
        Unreadable file, unknown marker or root label (named).
    """
    p = Path(path)
    points, labels, rate, unit = read_c3d_markers(p)
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"scale must be a positive number, got {scale!r}")
    index = {name: i for i, name in enumerate(labels)}

    def pick(names: Sequence[str], what: str) -> list[int]:
        out = []
        for n in names:
            if n not in index:
                raise MocapFormatError(
                    p, None, f"{what} marker {n!r} is not in the file (it has {', '.join(labels)})"
                )
            out.append(index[n])
        return out

    keep = list(range(len(labels))) if markers is None else pick(markers, "the")
    if not keep:
        raise ValueError("markers is empty")
    P = points[:, keep] * float(scale)
    if root is not None:
        if len(root) == 0:
            raise ValueError("root is empty; give the labels of the root markers or None")
        R = points[:, pick(root, "root")] * float(scale)
        origin = R.mean(axis=1, keepdims=True)  # NaN when a root marker is missing
        P = P - origin
    poses = P.reshape(P.shape[0], -1)
    mask = np.isnan(poses)
    names = [labels[i] for i in keep]
    meta = {
        "source": str(p),
        "unit": unit,
        "scale": float(scale),
        "root": list(root) if root is not None else None,
        "representation": "marker positions relative to the mean of the root markers, lab axes"
        if root is not None
        else "absolute marker positions, lab axes",
    }
    cols = [f"{n}.{a}" for n in names for a in "xyz"]
    return PoseTake(poses, mask, 1.0 / rate, names, cols, str(p), meta)
