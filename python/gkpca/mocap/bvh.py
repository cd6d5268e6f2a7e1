"""BVH (Biovision hierarchy) reader and writer.

Conventions (see ``docs/mocap.md``):

* Any hierarchy, any channel subset and order per joint, ``End Site`` leaves,
  LF, CRLF or CR line endings; one ``ROOT``.
* A joint's local transform is ``T(translation) @ R``, with ``R`` the product
  of its rotation channels in the listed order (``Zrotation Yrotation
  Xrotation`` gives ``Rz @ Ry @ Rx``), angles in degrees.
* Root position channels are the root's absolute world position (the root
  ``OFFSET`` is used only for axes without a position channel). On other joints
  position channels replace the ``OFFSET`` for that axis.
* cgspeed files start with a synthetic reference pose; see
  ``drop_reference_frame`` in :func:`read_bvh`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from . import _textio
from ._bvh_write import format_bvh, write_bvh
from .errors import MocapFormatError
from .motion import Motion
from .rotations import euler_to_matrix
from .skeleton import POSITION_CHANNELS, ROTATION_CHANNELS, Skeleton

__all__ = ["read_bvh", "write_bvh", "parse_bvh", "format_bvh", "DropReference"]

DropReference = Literal["auto"] | bool
_CHANNELS = {c.lower(): c for c in POSITION_CHANNELS + ROTATION_CHANNELS}


def read_text(path: str | os.PathLike[str]) -> str:
    """Read a text file, reporting unreadable, oversized or binary content as a format error
    (see :mod:`gkpca.mocap._textio`)."""
    return _textio.read_text(path)


class _Tokens:
    """Whitespace tokens of the hierarchy section with their line numbers."""

    def __init__(self, path: str, lines: list[str]) -> None:
        self.path = path
        self.items: list[tuple[str, int]] = []
        self.motion_line: int | None = None
        for no, line in enumerate(lines, start=1):
            words = line.split()
            if words and words[0].upper() == "MOTION":
                self.motion_line = no
                break
            for w in words:
                # tolerate braces glued to words: "{OFFSET" or "Hips{"
                parts = w.replace("{", " { ").replace("}", " } ").split()
                self.items.extend((p, no) for p in parts)
        self.pos = 0
        self.last_line = max(len(lines), 1)

    def error(self, message: str, line: int | None = None) -> MocapFormatError:
        if line is None:
            line = self.items[self.pos][1] if self.pos < len(self.items) else self.last_line
        return MocapFormatError(self.path, line, message)

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None

    def line(self) -> int:
        return self.items[self.pos][1] if self.pos < len(self.items) else self.last_line

    def next(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise self.error(f"unexpected end of hierarchy, expected {what}")
        item = self.items[self.pos]
        self.pos += 1
        return item

    def expect(self, word: str) -> int:
        tok, line = self.next(repr(word))
        if tok.upper() != word.upper():
            raise self.error(f"expected {word!r}, found {tok!r}", line)
        return line

    def number(self, what: str, anchor: int | None = None) -> float:
        tok, line = self.next(what)
        if anchor is not None and line != anchor:
            raise self.error(f"expected a number for {what} on this line", anchor)
        try:
            value = float(tok)
        except ValueError:
            raise self.error(f"expected a number for {what}, found {tok!r}", line) from None
        return _textio.check_value(self.path, line, value, what)


def _parse_hierarchy(
    tk: _Tokens,
) -> tuple[list[str], list[int], list[list[float]], list[bool], list[tuple[str, ...]]]:
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    ends: list[bool] = []
    chans: list[tuple[str, ...]] = []

    def node_name(kind_line: int) -> str:
        words = []
        while tk.peek() is not None and tk.peek() != "{" and tk.line() == kind_line:
            words.append(tk.next("a name")[0])
        if not words:
            raise tk.error("missing joint name", kind_line)
        return " ".join(words)

    # Iterative (an explicit stack of open joints), so that deep nesting cannot exhaust
    # Python's recursion limit: [index, name, is_end, line, seen_offset]
    stack: list[list[object]] = []
    seen: set[str] = set()

    def open_node(name: str, parent: int, is_end: bool, line: int) -> None:
        idx = len(names)
        if name in seen:
            raise tk.error(f"duplicate joint name {name!r}", line)
        seen.add(name)
        names.append(name)
        parents.append(parent)
        ends.append(is_end)
        offsets.append([0.0, 0.0, 0.0])
        chans.append(())
        tk.expect("{")
        stack.append([idx, name, is_end, line, False])

    def parse_nodes() -> None:
        while stack:
            frame = stack[-1]
            idx, name, is_end, line = int(frame[0]), str(frame[1]), bool(frame[2]), int(frame[3])  # type: ignore[call-overload]
            tok = tk.peek()
            if tok is None:
                raise tk.error(f"unexpected end of file inside {name!r} (missing '}}')")
            up = tok.upper()
            if tok == "}":
                tk.next("}")
                if not frame[4]:
                    raise tk.error(f"joint {name!r} has no OFFSET", line)
                stack.pop()
                continue
            if up == "OFFSET":
                oline = tk.next("OFFSET")[1]
                offsets[idx] = [tk.number("OFFSET", oline) for _ in range(3)]
                frame[4] = True
            elif up == "CHANNELS":
                cline = tk.next("CHANNELS")[1]
                if is_end:
                    raise tk.error("an End Site cannot have CHANNELS", cline)
                count = tk.number("the channel count", cline)
                if count != int(count) or not 0 <= count <= 6:
                    raise tk.error(f"bad channel count {count:g}", cline)
                lst = []
                for _ in range(int(count)):
                    ctok, cl = tk.next("a channel name")
                    if ctok.lower() not in _CHANNELS or cl != cline:
                        raise tk.error(
                            f"unknown channel {ctok!r} (channel count {int(count)} "
                            "may not match the names)",
                            cline,
                        )
                    lst.append(_CHANNELS[ctok.lower()])
                if len(set(lst)) != len(lst):
                    raise tk.error(f"repeated channel in {lst}", cline)
                chans[idx] = tuple(lst)
            elif up == "JOINT":
                jline = tk.next("JOINT")[1]
                if is_end:
                    raise tk.error("an End Site cannot have children", jline)
                open_node(node_name(jline), idx, False, jline)
            elif up == "END":
                eline = tk.next("End")[1]
                if is_end:
                    raise tk.error("an End Site cannot have children", eline)
                tk.expect("Site")
                open_node(_end_name(name, names), idx, True, eline)
            else:
                raise tk.error(f"unexpected {tok!r} in joint {name!r}")

    if tk.peek() is None or tk.peek().upper() != "HIERARCHY":  # type: ignore[union-attr]
        raise tk.error("not a BVH file: expected 'HIERARCHY' first", 1)
    tk.next("HIERARCHY")
    rline = tk.expect("ROOT")
    open_node(node_name(rline), -1, False, rline)
    parse_nodes()
    if tk.peek() is not None:
        tok = tk.peek()
        msg = "only one ROOT is supported" if tok.upper() == "ROOT" else f"unexpected {tok!r}"  # type: ignore[union-attr]
        raise tk.error(msg)
    return names, parents, offsets, ends, chans


def _end_name(parent: str, names: list[str]) -> str:
    base = f"{parent}_End"
    name, k = base, 1
    while name in names:
        k += 1
        name = f"{base}{k}"
    return name


def _header_value(path: str, lines: list[str], no: int, key: str) -> tuple[str, int]:
    """Value after ``key`` (e.g. 'Frames:') on the next non-blank line from ``no`` (0-based)."""
    while no < len(lines) and not lines[no].strip():
        no += 1
    if no >= len(lines):
        raise MocapFormatError(path, len(lines), f"truncated file: missing {key!r}")
    text = lines[no].strip()
    compact = "".join(text.split()).lower()
    want = "".join(key.split()).lower()
    if not compact.startswith(want):
        raise MocapFormatError(path, no + 1, f"expected {key!r}, found {text[:40]!r}")
    head = text.split(":", 1)
    return (head[1].strip() if len(head) == 2 else ""), no + 1


def _parse_motion(
    path: str, lines: list[str], motion_line: int, n_channels: int
) -> tuple[NDArray[np.float64], float, int]:
    value, no = _header_value(path, lines, motion_line, "Frames:")
    try:
        n_frames = int(value)
    except ValueError:
        raise MocapFormatError(path, no, f"bad frame count {value!r}") from None
    if n_frames <= 0:
        raise MocapFormatError(path, no, f"empty motion (Frames: {n_frames})")
    value, no = _header_value(path, lines, no, "Frame Time:")
    try:
        frame_time = float(value)
    except ValueError:
        raise MocapFormatError(path, no, f"bad frame time {value!r}") from None
    _textio.check_frame_time(path, no, frame_time)
    rows: list[list[str]] = []
    row_lines: list[int] = []
    for k in range(no, len(lines)):
        words = lines[k].split()
        if not words:
            continue
        if len(rows) == n_frames:
            raise MocapFormatError(path, k + 1, f"more frame lines than 'Frames: {n_frames}'")
        if len(words) != n_channels:
            raise MocapFormatError(
                path,
                k + 1,
                f"frame has {len(words)} values, the hierarchy declares {n_channels} channels",
            )
        rows.append(words)
        row_lines.append(k + 1)
    if len(rows) < n_frames:
        raise MocapFormatError(
            path, len(lines), f"truncated file: {len(rows)} of {n_frames} frames present"
        )
    data = _to_float(path, rows, row_lines, n_channels)
    return data, frame_time, n_frames


def _to_float(
    path: str, rows: list[list[str]], row_lines: list[int], width: int
) -> NDArray[np.float64]:
    """Convert rows of number strings, naming the line of any bad value."""
    flat = [w for r in rows for w in r]
    try:
        data = np.array(flat, dtype=np.float64).reshape(len(rows), width)
    except ValueError:
        for r, ln in zip(rows, row_lines, strict=True):
            for w in r:
                try:
                    float(w)
                except ValueError:
                    raise MocapFormatError(path, ln, f"not a number: {w!r}") from None
        raise
    bad = ~np.isfinite(data)
    if bad.any():
        first = int(np.flatnonzero(bad.any(axis=1))[0])
        raise MocapFormatError(path, row_lines[first], "NaN or infinite value in frame data")
    big = np.abs(data) > _textio.MAX_ABS_VALUE
    if big.any():
        first = int(np.flatnonzero(big.any(axis=1))[0])
        raise MocapFormatError(
            path,
            row_lines[first],
            f"frame value beyond {_textio.MAX_ABS_VALUE:g} in magnitude",
        )
    return data


def parse_bvh(
    text: str,
    path: str = "<string>",
    drop_reference_frame: DropReference = "auto",
) -> Motion:
    """Parse BVH text into a :class:`~gkpca.mocap.Motion`.

    Parameters
    ----------
    text : str
        File contents.
    path : str
        Name used in error messages and as the motion's name.
    drop_reference_frame : {"auto", True, False}
        See :func:`read_bvh`.

    Returns
    -------
    Motion

    Raises
    ------
    MocapFormatError
        On any malformed input, naming ``path`` and the line.

    Examples
    --------
    >>> text = '''HIERARCHY
    ... ROOT hip
    ... { OFFSET 0 0 0
    ...   CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
    ...   End Site
    ...   { OFFSET 0 1 0 }
    ... }
    ... MOTION
    ... Frames: 1
    ... Frame Time: 0.1
    ... 0 0 0 90 0 0
    ... '''
    >>> m = parse_bvh(text)
    >>> m.poses.round(6) + 0.0
    array([[0., 1., 0.]])
    """
    lines = _textio.split_lines(text)
    tk = _Tokens(path, lines)
    names, parents, offsets, ends, chans = _parse_hierarchy(tk)
    if tk.motion_line is None:
        raise MocapFormatError(path, max(len(lines), 1), "truncated file: no MOTION section")
    sk = Skeleton(names, parents, offsets, ends, chans)
    n_channels = sum(len(c) for c in chans)
    data, frame_time, n_frames = _parse_motion(path, lines, tk.motion_line, n_channels)

    F, n = n_frames, sk.n_nodes
    rotations = np.broadcast_to(np.eye(3), (F, n, 3, 3)).copy()
    trans = np.broadcast_to(sk.offsets, (F, n, 3)).copy()
    has_trans = False
    col = 0
    for i, ch in enumerate(chans):
        if not ch:
            continue
        block = data[:, col : col + len(ch)]
        col += len(ch)
        rot_cols = [k for k, c in enumerate(ch) if c in ROTATION_CHANNELS]
        if rot_cols:
            order = "".join(ch[k][0] for k in rot_cols)
            rotations[:, i] = euler_to_matrix(np.radians(block[:, rot_cols]), order)
        for k, c in enumerate(ch):
            if c in POSITION_CHANNELS:
                trans[:, i, "XYZ".index(c[0])] = block[:, k]
                has_trans = has_trans or i > 0
    root_positions = trans[:, 0].copy()
    trans[:, 0] = sk.offsets[0]
    full = Motion(
        sk, rotations, root_positions, frame_time, trans if has_trans else None, Path(path).name
    )
    chain = tuple(range(full.root_node + 1))
    dropped = _decide_drop(path, drop_reference_frame, data, chans, rotations, chain)
    if not dropped:
        return full
    return Motion(
        sk,
        rotations[1:],
        root_positions[1:],
        frame_time,
        trans[1:] if has_trans else None,
        Path(path).name,
        reference_frame=full[:1],
    )


def _decide_drop(
    path: str,
    option: DropReference,
    data: NDArray[np.float64],
    chans: list[tuple[str, ...]],
    rotations: NDArray[np.float64],
    root_chain: tuple[int, ...] = (0,),
) -> bool:
    if option is True:
        if len(data) < 2:
            raise MocapFormatError(
                path, None, "cannot drop the reference frame of a 1-frame motion"
            )
        return True
    if option is False:
        return False
    if option != "auto":
        raise ValueError(f"drop_reference_frame must be 'auto', True or False, got {option!r}")
    return looks_like_reference_frame(data, chans, rotations, root_chain)


def looks_like_reference_frame(
    data: NDArray[np.float64],
    chans: list[tuple[str, ...]],
    rotations: NDArray[np.float64],
    root_chain: tuple[int, ...] = (0,),
) -> bool:
    """Whether frame 0 is a cgspeed-style synthetic reference pose.

    Recognised by what it is (:func:`gkpca.mocap.rig.is_reference_frame`):
    whole-degree rotations where the next frame has fractional ones, the rest
    pose (body root unrotated, most channels 0) and the next frame's root
    position (``root_chain``: the root and the static nodes above the body's
    root). As before, also when frame 0 has whole-degree rotations (frame 1
    not), there are at least 3 frames, and the joint rotations jump from frame 0 to frame 1 by
    more than 5 times the largest frame-to-frame jump among frames
    1..min(60, n). A captured first frame, even a glitched one, is neither.
    """
    from .rig import is_reference_frame

    if len(data) < 2:
        return False
    rot_cols: list[int] = []
    root_pos: list[int] = []
    root_rot: list[int] = []
    col = 0
    for i, ch in enumerate(chans):
        for k, c in enumerate(ch):
            is_rot = c in ROTATION_CHANNELS
            if is_rot:
                rot_cols.append(col + k)
            if i in root_chain:
                (root_rot if is_rot else root_pos).append(col + k)
        col += len(ch)
    scale = float(np.max(np.abs(data[:2, root_pos]), initial=1.0))
    if is_reference_frame(data[:, rot_cols], data[:, root_pos], data[:, root_rot], scale):
        return True
    if len(data) < 3:
        return False
    first, second = data[0, rot_cols], data[1, rot_cols]
    if not np.all(np.abs(first - np.round(first)) < 1e-9):
        return False
    if np.all(np.abs(second - np.round(second)) < 1e-9):
        return False  # whole degrees everywhere: a quantised file, nothing synthetic
    R = rotations[: min(len(rotations), 61), 1:]
    steps = np.linalg.norm((R[1:] - R[:-1]).reshape(len(R) - 1, -1), axis=1)
    later = steps[1:].max() if len(steps) > 1 else 0.0
    return bool(steps[0] > 5.0 * later and steps[0] > 1e-6)


def read_bvh(path: str | os.PathLike[str], drop_reference_frame: DropReference = "auto") -> Motion:
    """Read a BVH file.

    Parameters
    ----------
    path : str or os.PathLike
    drop_reference_frame : {"auto", True, False}
        cgspeed's CMU conversions put a made-up reference pose in frame 1.
        ``True`` always drops the first frame, ``False`` never does, and
        ``"auto"`` (default) drops it when it looks synthetic (see
        :func:`looks_like_reference_frame`). The outcome is recorded in
        ``Motion.reference_frame_dropped``.

    Returns
    -------
    Motion

    Raises
    ------
    MocapFormatError

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from gkpca.mocap import procedural
    >>> with tempfile.TemporaryDirectory() as d:
    ...     p = pathlib.Path(d) / "w.bvh"
    ...     procedural.walking(n_frames=8, seed=0).save(p)
    ...     read_bvh(p, drop_reference_frame=False).n_frames
    8
    """
    text = read_text(path)
    return parse_bvh(text, os.fspath(path), drop_reference_frame)
