"""Writing BVH: the text of a :class:`~gkpca.mocap.Motion` (its skeleton, channels and frame
time), written atomically.

This module does not import :mod:`gkpca.mocap.motion` (``Motion.save`` calls it), so that the
reader (:mod:`gkpca.mocap.bvh`, which builds ``Motion`` objects) and the motion type do not
import each other; :mod:`gkpca.mocap.bvh` re-exports :func:`write_bvh` and
:func:`format_bvh`.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import TYPE_CHECKING

from .._fsutil import write_atomic

if TYPE_CHECKING:
    from .motion import Motion

__all__ = ["format_bvh", "write_bvh"]


def _fmt(x: float) -> str:
    s = f"{x:.9g}"
    return "0" if s in ("-0", "0") else s


def format_bvh(motion: Motion) -> Iterator[str]:
    """Yield the lines of the BVH text for ``motion`` (see :meth:`Motion.save`)."""
    sk = motion.skeleton
    layout = {i: (pos, order) for i, pos, order in motion._write_layout()}
    yield "HIERARCHY"

    # iterative depth-first walk (no recursion limit on deep hierarchies); an entry with
    # close=True emits a joint's closing brace after its children
    stack: list[tuple[int, int, bool]] = [(0, 0, False)]
    while stack:
        i, depth, close = stack.pop()
        pad = "\t" * depth
        if close:
            yield f"{pad}}}"
            continue
        if sk.end_site[i]:
            yield f"{pad}End Site"
        else:
            yield f"{pad}{'ROOT' if i == 0 else 'JOINT'} {sk.names[i]}"
        yield f"{pad}{{"
        off = (0.0, 0.0, 0.0) if i == 0 else sk.offsets[i]
        yield f"{pad}\tOFFSET " + " ".join(_fmt(v) for v in off)
        if not sk.end_site[i]:
            pos, order = layout[i]
            ch = list(pos) + [f"{a}rotation" for a in order]
            yield f"{pad}\tCHANNELS {len(ch)} " + " ".join(ch)
        stack.append((i, depth, True))
        stack.extend((c, depth + 1, False) for c in reversed(sk.children(i)))
    yield "MOTION"
    yield f"Frames: {motion.n_frames}"
    yield f"Frame Time: {_fmt(motion.frame_time)}"
    for row in motion.channels:
        yield " ".join(_fmt(v) for v in row)


def _check_order(motion: Motion) -> None:
    """BVH nests children inside parents: depth-first order must match storage order."""
    sk = motion.skeleton
    order: list[int] = []
    stack = [0]
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(sk.children(i)))
    if order != list(range(sk.n_nodes)):
        raise ValueError("skeleton nodes are not in depth-first order; cannot write BVH")


def write_bvh(motion: Motion, path: str | os.PathLike[str]) -> None:
    """Write ``motion`` to ``path`` as BVH, atomically (temp file + rename).

    Parameters
    ----------
    motion : Motion
    path : str or os.PathLike

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from gkpca.mocap import procedural
    >>> with tempfile.TemporaryDirectory() as d:
    ...     write_bvh(procedural.boxing(n_frames=4, seed=0), pathlib.Path(d) / "b.bvh")
    """
    _check_order(motion)
    text = "\n".join(format_bvh(motion)) + "\n"
    write_atomic(path, text)
