"""Motion capture in and out: BVH and ASF/AMC files, the seed's pose vectors, procedural motions.

The main entry points are :func:`load` (any supported file to a :class:`Motion`),
:attr:`Motion.poses` (the pose vectors the de-noisers work on),
:meth:`Motion.with_poses` (pose vectors back to joint rotations) and
:meth:`Motion.save` (BVH output). :mod:`gkpca.mocap.procedural` generates the
default walking and boxing motions.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from . import procedural, rig
from .asf import AsfSkeleton, read_amc, read_asf
from .bvh import DropReference, read_bvh, write_bvh
from .errors import MocapFormatError, ParseError
from .motion import Motion
from .npz import PoseTake, load_npz, save_npz
from .rig import joint_side
from .skeleton import Skeleton

__all__ = [
    "load",
    "Motion",
    "Skeleton",
    "AsfSkeleton",
    "MocapFormatError",
    "ParseError",
    "read_bvh",
    "write_bvh",
    "read_asf",
    "read_amc",
    "procedural",
    "rig",
    "joint_side",
    "PoseTake",
    "load_npz",
    "save_npz",
    "load_c3d",
]


def load(
    path: str | os.PathLike[str],
    skeleton: str | os.PathLike[str] | AsfSkeleton | None = None,
    *,
    drop_reference_frame: DropReference = "auto",
    frame_time: float | None = None,
) -> Motion:
    """Load a motion-capture file (``.bvh`` or ``.amc``) as a :class:`Motion`.

    Parameters
    ----------
    path : str or os.PathLike
        A BVH or AMC file.
    skeleton : path or AsfSkeleton, optional
        The ASF skeleton of an AMC file. ``None`` looks for ``<subject>.asf``
        beside it (``35_01.amc`` -> ``35.asf``). Ignored for BVH.
    drop_reference_frame : {"auto", True, False}
        Whether to drop a leading reference pose (cgspeed BVH files have one).
        ``"auto"`` detects a synthetic first frame in BVH files (never drops
        for AMC); the outcome is in ``Motion.reference_frame_dropped``.
    frame_time : float, optional
        Override the frame time (AMC default: 1/120 s, CMU's capture rate).

    Returns
    -------
    Motion

    Raises
    ------
    MocapFormatError
        Malformed or unsupported input (message names the file and line).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = pathlib.Path(d) / "walk.bvh"
    ...     procedural.walking(n_frames=12, seed=3).save(p)
    ...     m = load(p)
    >>> m.n_frames, m.reference_frame_dropped
    (12, False)
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in (".npz", ".c3d"):
        raise MocapFormatError(
            p, None, f"a {suffix} take is a pose matrix, not a Motion: use load_npz or load_c3d"
        )
    if suffix == ".bvh":
        m = read_bvh(p, drop_reference_frame=drop_reference_frame)
    elif suffix == ".amc":
        m = read_amc(p, skeleton, frame_time=frame_time or 1 / 120)
        if drop_reference_frame is True:
            m = _drop_first(m)
    elif suffix == ".asf":
        raise MocapFormatError(p, None, "an ASF file is a skeleton only; load its .amc motion")
    else:
        raise MocapFormatError(p, None, f"unknown motion file type {p.suffix!r} (use .bvh or .amc)")
    if frame_time is not None and suffix == ".bvh":
        m = Motion(
            m.skeleton,
            m.rotations,
            m.root_positions,
            frame_time,
            m.translations,
            m.name,
            m.reference_frame_dropped,
            reference_frame=m.reference_frame,
            root_node=m.root_node,
        )
    return m


def load_c3d(path: str | os.PathLike[str], root: Any = None, **kwargs: Any) -> PoseTake:
    """C3D markers as a pose matrix (:func:`gkpca.mocap.c3d.load_c3d`; needs ``gkpca[c3d]``)."""
    from .c3d import load_c3d as _load_c3d

    return _load_c3d(path, root, **kwargs)


def _drop_first(m: Motion) -> Motion:
    if m.n_frames < 2:
        raise MocapFormatError(m.name, None, "cannot drop the reference frame of a 1-frame motion")
    rest = m[1:]
    return Motion(
        rest.skeleton,
        rest.rotations,
        rest.root_positions,
        rest.frame_time,
        rest.translations,
        rest.name,
        reference_frame=m[:1],
    )
