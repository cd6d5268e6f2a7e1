"""Acclaim ASF (skeleton) and AMC (motion) reader.

Conventions (see ``docs/mocap.md``):

* ``axis ax ay az ORDER`` gives the bone's local frame ``C``: rotations about
  the listed axes applied in the listed order, so ``XYZ`` is ``Rz Ry Rx``.
  The root uses ``orientation`` with its ``axis`` order.
* AMC values follow the bone's ``dof`` order (root: ``order``); rotations are
  applied in that order too (``rx ry rz`` gives ``M = Rz Ry Rx``).
* A bone's local rotation is ``L = C M C^-1``; at rest (all dofs zero) every
  bone points along its ``direction`` (global frame) with its ``length``.
* Angles are in the ASF ``:units angle`` (``deg`` default, or ``rad``), unless
  the AMC header says ``:DEGREES`` or ``:RADIANS``. Lengths stay in file units
  (``:units length L`` is recorded in ``Skeleton.units`` and gives
  ``Skeleton.unit_mm = 25.4 / L``, the CMU inch convention; not applied).
* Root translation: the AMC ``TX TY TZ`` values are the root's world position;
  axes without a translation dof use the root ``position``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ._textio import check_value, split_lines
from .bvh import read_text
from .errors import MocapFormatError
from .rig import asf_unit_mm
from .rotations import euler_to_matrix
from .skeleton import Skeleton

if TYPE_CHECKING:
    from .motion import Motion

__all__ = ["AsfSkeleton", "read_asf", "read_amc", "parse_asf", "parse_amc"]


@dataclass
class _Bone:
    name: str
    line: int
    direction: NDArray[np.float64] | None = None
    length: float | None = None
    axis: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    axis_order: str = "XYZ"
    dof: tuple[str, ...] = ()


@dataclass(frozen=True)
class AsfSkeleton:
    """A parsed ASF file: the generic :class:`Skeleton` plus the Acclaim data needed for AMC.

    Attributes
    ----------
    skeleton : Skeleton
        Root node, one node per bone (at the bone's proximal end), one end-site
        node ``<bone>_end`` at the tip of every leaf bone.
    path : str
    bones : tuple of str
        Bone names in skeleton order (root first).
    dofs : dict
        Channel names per bone as listed in ``dof`` (root: ``order``), lower case.
    frames : dict
        The ``C`` matrix of every bone (root included).
    root_position : ndarray
    angle_unit : {"deg", "rad"}
    """

    skeleton: Skeleton
    path: str
    bones: tuple[str, ...]
    dofs: dict[str, tuple[str, ...]]
    frames: dict[str, NDArray[np.float64]]
    node_of: dict[str, int]
    root_position: NDArray[np.float64]
    angle_unit: str


def _floats(path: str, line: int, words: list[str], n: int, what: str) -> NDArray[np.float64]:
    if len(words) < n:
        raise MocapFormatError(path, line, f"expected {n} numbers for {what}")
    try:
        vals = np.array([float(w) for w in words[:n]])
    except ValueError:
        raise MocapFormatError(
            path, line, f"non-numeric value in {what}: {' '.join(words)!r}"
        ) from None
    if not np.all(np.isfinite(vals)):
        raise MocapFormatError(path, line, f"non-finite value in {what}")
    for v in vals:
        check_value(path, line, float(v), what)
    return vals


def _order(path: str, line: int, token: str) -> str:
    up = token.upper()
    if len(up) != 3 or sorted(up) != ["X", "Y", "Z"]:
        raise MocapFormatError(path, line, f"bad axis order {token!r}")
    return up


def parse_asf(text: str, path: str = "<string>") -> AsfSkeleton:
    """Parse ASF text.

    Parameters
    ----------
    text : str
    path : str
        Name used in error messages.

    Returns
    -------
    AsfSkeleton

    Raises
    ------
    MocapFormatError

    Examples
    --------
    >>> asf = parse_asf('''
    ... :units
    ...   angle deg
    ... :root
    ...   order TX TY TZ RX RY RZ
    ...   axis XYZ
    ...   position 0 0 0
    ...   orientation 0 0 0
    ... :bonedata
    ...   begin
    ...     name thigh
    ...     direction 0 -1 0
    ...     length 4
    ...     axis 0 0 0 XYZ
    ...     dof rx ry rz
    ...   end
    ... :hierarchy
    ...   begin
    ...     root thigh
    ...   end
    ... ''')
    >>> asf.skeleton.names
    ('root', 'thigh', 'thigh_end')
    """
    lines = split_lines(text)
    section = ""
    angle_unit = "deg"
    length_unit = ""
    length_mm: float | None = None
    root_order: tuple[str, ...] | None = None
    root_axis = "XYZ"
    root_position = np.zeros(3)
    root_orientation = np.zeros(3)
    bones: dict[str, _Bone] = {}
    bone: _Bone | None = None
    hierarchy: dict[str, list[str]] = {}
    hier_line: dict[str, int] = {}
    in_hier = False
    seen_root = seen_bones = seen_hier = False
    last_key = ""
    for no, raw in enumerate(lines, start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        words = line.split()
        key = words[0].lower()
        if key.startswith(":"):
            if bone is not None:
                raise MocapFormatError(path, no, f"bone {bone.name!r} lacks 'end'")
            section = key
            seen_root |= section == ":root"
            seen_bones |= section == ":bonedata"
            seen_hier |= section == ":hierarchy"
            if section in (":version", ":name", ":documentation", ":units", ":root"):
                continue
            if section in (":bonedata", ":hierarchy", ":skin"):
                continue
            raise MocapFormatError(path, no, f"unknown ASF section {words[0]!r}")
        if section == ":units":
            if len(words) < 2:
                raise MocapFormatError(path, no, f"units entry {line!r} lacks a value")
            if key == "angle":
                unit = words[1].lower()
                if unit not in ("deg", "rad"):
                    raise MocapFormatError(path, no, f"unknown angle unit {words[1]!r}")
                angle_unit = unit
            elif key == "length":
                length_mm = asf_unit_mm(float(_floats(path, no, words[1:], 1, "length unit")[0]))
                length_unit = f"ASF length unit (:units length {words[1]})"
        elif section == ":root":
            if key == "order":
                toks = tuple(w.lower() for w in words[1:])
                allowed = {"tx", "ty", "tz", "rx", "ry", "rz"}
                if not toks or any(t not in allowed for t in toks) or len(set(toks)) != len(toks):
                    raise MocapFormatError(path, no, f"bad root order {line!r}")
                root_order = toks
            elif key == "axis":
                if len(words) != 2:
                    raise MocapFormatError(path, no, "root axis needs one order like XYZ")
                root_axis = _order(path, no, words[1])
            elif key == "position":
                root_position = _floats(path, no, words[1:], 3, "root position")
            elif key == "orientation":
                root_orientation = _floats(path, no, words[1:], 3, "root orientation")
            else:
                raise MocapFormatError(path, no, f"unknown root entry {words[0]!r}")
        elif section == ":bonedata":
            if key == "begin":
                if bone is not None:
                    raise MocapFormatError(path, no, "'begin' inside a bone")
                bone = _Bone(name="", line=no)
                last_key = ""
                continue
            if bone is None:
                raise MocapFormatError(path, no, f"{words[0]!r} outside begin/end")
            if key == "end":
                if not bone.name:
                    raise MocapFormatError(path, bone.line, "bone without a name")
                if bone.direction is None or bone.length is None:
                    raise MocapFormatError(
                        path, no, f"bone {bone.name!r} lacks direction or length"
                    )
                if bone.name in bones or bone.name == "root":
                    raise MocapFormatError(path, bone.line, f"duplicate bone {bone.name!r}")
                bones[bone.name] = bone
                bone = None
            elif key == "name":
                if len(words) != 2:
                    raise MocapFormatError(path, no, "bone name must be one word")
                bone.name = words[1]
            elif key == "direction":
                d = _floats(path, no, words[1:], 3, "direction")
                nd = float(np.linalg.norm(d))
                bone.direction = d / nd if nd > 0 else d
            elif key == "length":
                bone.length = float(_floats(path, no, words[1:], 1, "length")[0])
                if bone.length < 0:
                    raise MocapFormatError(path, no, "negative bone length")
            elif key == "axis":
                bone.axis = _floats(path, no, words[1:], 3, "axis")
                if len(words) != 5:
                    raise MocapFormatError(path, no, "axis needs 3 angles and an order like XYZ")
                bone.axis_order = _order(path, no, words[4])
            elif key == "dof":
                toks = tuple(w.lower() for w in words[1:])
                for t in toks:
                    if t in ("tx", "ty", "tz", "l"):
                        raise MocapFormatError(
                            path, no, f"translation/length dof {t!r} is not supported"
                        )
                    if t not in ("rx", "ry", "rz"):
                        raise MocapFormatError(path, no, f"unknown dof {t!r}")
                if len(set(toks)) != len(toks):
                    raise MocapFormatError(path, no, f"repeated dof in {line!r}")
                bone.dof = toks
            elif key in ("id", "limits", "bodymass", "cofmass") or (
                last_key == "limits" and words[0].startswith("(")
            ):
                if key == "limits":
                    last_key = "limits"
                continue
            else:
                raise MocapFormatError(path, no, f"unknown bone entry {words[0]!r}")
            last_key = key
        elif section == ":hierarchy":
            if key == "begin":
                in_hier = True
                continue
            if key == "end":
                in_hier = False
                continue
            if not in_hier:
                raise MocapFormatError(path, no, f"{words[0]!r} outside begin/end")
            parent = words[0]
            if parent != "root" and parent not in bones:
                raise MocapFormatError(path, no, f"unknown bone {parent!r} in hierarchy")
            for child in words[1:]:
                if child not in bones:
                    raise MocapFormatError(path, no, f"unknown bone {child!r} in hierarchy")
                if child in hier_line:
                    raise MocapFormatError(path, no, f"bone {child!r} has two parents")
                hier_line[child] = no
                hierarchy.setdefault(parent, []).append(child)
        elif section in (":documentation", ":name", ":version", ":skin"):
            continue
        else:
            raise MocapFormatError(path, no, f"unexpected {words[0]!r} before any section")
    end_line = max(len(lines), 1)
    if bone is not None:
        raise MocapFormatError(path, end_line, f"truncated file: bone {bone.name!r} lacks 'end'")
    if not (seen_root and seen_bones and seen_hier):
        missing = [
            s
            for s, ok in (
                (":root", seen_root),
                (":bonedata", seen_bones),
                (":hierarchy", seen_hier),
            )
            if not ok
        ]
        raise MocapFormatError(
            path, end_line, f"not a complete ASF file: missing {', '.join(missing)}"
        )
    if root_order is None:
        root_order = ("tx", "ty", "tz", "rx", "ry", "rz")
    unplaced = [b for b in bones if b not in hier_line]
    if unplaced:
        raise MocapFormatError(
            path, bones[unplaced[0]].line, f"bone {unplaced[0]!r} is not in the hierarchy"
        )
    # Depth-first walk from the root (a cycle cannot reach the root, so it shows up as unplaced).
    names = ["root"]
    parents = [-1]
    offsets: list[NDArray[np.float64]] = [root_position]
    ends = [False]
    order_bones = ["root"]
    node_of = {"root": 0}

    def vec(b: str) -> NDArray[np.float64]:
        bb = bones[b]
        assert bb.direction is not None and bb.length is not None
        return bb.length * bb.direction

    def place(b: str, parent_node: int, parent_bone: str) -> int:
        idx = len(names)
        node_of[b] = idx
        names.append(b)
        parents.append(parent_node)
        offsets.append(np.zeros(3) if parent_bone == "root" else vec(parent_bone))
        ends.append(False)
        order_bones.append(b)
        return idx

    # iterative depth-first walk (no recursion limit on long chains); ("end", ...) entries add
    # a leaf bone's end site after the bone
    todo: list[tuple[str, str, int, str]] = [
        ("bone", c, 0, "root") for c in reversed(hierarchy.get("root", []))
    ]
    while todo:
        kind, b, parent_node, parent_bone = todo.pop()
        if kind == "end":
            names.append(f"{b}_end")
            parents.append(parent_node)
            offsets.append(vec(b))
            ends.append(True)
            continue
        if b in node_of:  # a bone listed under two parents
            raise MocapFormatError(path, hier_line.get(b), f"bone {b!r} has two parents")
        idx = place(b, parent_node, parent_bone)
        kids = hierarchy.get(b, [])
        if not kids:
            todo.append(("end", b, idx, b))
        todo.extend(("bone", k, idx, b) for k in reversed(kids))
    if len(order_bones) - 1 != len(bones):
        lost = [b for b in bones if b not in node_of]
        raise MocapFormatError(
            path, hier_line[lost[0]], f"bone {lost[0]!r} is not connected to the root (cycle?)"
        )
    for b in bones.values():
        if b.length and not np.linalg.norm(b.direction):  # type: ignore[arg-type]
            raise MocapFormatError(path, b.line, f"bone {b.name!r} has a zero direction")
    zyx = ("Zrotation", "Yrotation", "Xrotation")
    channels: list[tuple[str, ...]] = [("Xposition", "Yposition", "Zposition") + zyx]
    channels += [() if e else zyx for e in ends[1:]]
    if len(set(names)) != len(names):
        raise MocapFormatError(
            path, None, "a bone name collides with a generated '<bone>_end' name"
        )
    sk = Skeleton(
        names, parents, np.array(offsets), ends, channels, units=length_unit, unit_mm=length_mm
    )
    to_rad = math.pi / 180.0 if angle_unit == "deg" else 1.0
    frames: dict[str, NDArray[np.float64]] = {
        "root": _axis_matrix(root_orientation * to_rad, root_axis)
    }
    dofs: dict[str, tuple[str, ...]] = {"root": root_order}
    for b in bones.values():
        frames[b.name] = _axis_matrix(b.axis * to_rad, b.axis_order)
        dofs[b.name] = b.dof
    return AsfSkeleton(
        sk, path, tuple(order_bones), dofs, frames, node_of, root_position, angle_unit
    )


def _axis_matrix(angles: NDArray[np.float64], order: str) -> NDArray[np.float64]:
    """Rotations by ``angles[k]`` about ``order[k]``, applied in order: ``XYZ`` -> ``Rz Ry Rx``."""
    return euler_to_matrix(angles[::-1], order[::-1])


def read_asf(path: str | os.PathLike[str]) -> AsfSkeleton:
    """Read an ASF skeleton file.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    AsfSkeleton

    Raises
    ------
    MocapFormatError

    Examples
    --------
    >>> read_asf("35.asf").skeleton.n_joints  # doctest: +SKIP
    31
    """
    return parse_asf(read_text(path), os.fspath(path))


def parse_amc(
    text: str, asf: AsfSkeleton, path: str = "<string>", frame_time: float = 1 / 120
) -> Motion:
    """Parse AMC text against a parsed ASF skeleton.

    Parameters
    ----------
    text : str
    asf : AsfSkeleton
    path : str
        Name used in errors and as the motion's name.
    frame_time : float
        AMC files carry no frame rate; CMU captured at 120 fps.

    Returns
    -------
    Motion

    Raises
    ------
    MocapFormatError
        Truncated frames, unknown bones, wrong value counts, non-numeric or
        non-finite values, empty motion.

    Examples
    --------
    >>> asf = parse_asf(":root\\n order TX TY TZ RX RY RZ\\n axis XYZ\\n"
    ...                 ":bonedata\\n begin\\n name a\\n direction 0 1 0\\n length 2\\n"
    ...                 " axis 0 0 0 XYZ\\n dof rx\\n end\\n"
    ...                 ":hierarchy\\n begin\\n root a\\n end\\n")
    >>> m = parse_amc(":DEGREES\\n1\\nroot 0 0 0 0 0 0\\na 90\\n", asf)
    >>> m.poses.round(6) + 0.0
    array([[0., 0., 0., 0., 0., 2.]])
    """
    from .motion import Motion

    lines = split_lines(text)
    dof_bones = [b for b in asf.bones if asf.dofs[b]]
    width = {b: len(asf.dofs[b]) for b in asf.bones}
    known = set(asf.bones)
    unit = asf.angle_unit
    values: dict[str, list[list[str]]] = {b: [] for b in dof_bones}
    lines_of: dict[str, list[int]] = {b: [] for b in dof_bones}
    frame_no: int | None = None
    frame_start = 0
    seen: set[str] = set()
    n_frames = 0

    def close_frame(at_line: int) -> None:
        missing = [b for b in dof_bones if b not in seen]
        if missing:
            raise MocapFormatError(
                path,
                at_line,
                f"frame {frame_no} (line {frame_start}) lacks bones: {', '.join(missing[:5])}",
            )

    for no, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith(":"):
            if n_frames:
                raise MocapFormatError(path, no, f"header keyword {line!r} after frame data")
            kw = line.upper()
            if kw == ":DEGREES":
                unit = "deg"
            elif kw == ":RADIANS":
                unit = "rad"
            continue
        words = line.split()
        if len(words) == 1 and words[0].lstrip("-").isdigit():
            number = int(words[0])
            if frame_no is not None:
                close_frame(no)
                if number != frame_no + 1:
                    raise MocapFormatError(path, no, f"frame number {number} follows {frame_no}")
            frame_no = number
            frame_start = no
            seen = set()
            n_frames += 1
            continue
        if frame_no is None:
            raise MocapFormatError(path, no, f"expected a frame number, found {line[:40]!r}")
        name = words[0]
        if name not in known:
            raise MocapFormatError(path, no, f"unknown bone {name!r} (not in the ASF skeleton)")
        if name in seen:
            raise MocapFormatError(path, no, f"bone {name!r} appears twice in frame {frame_no}")
        if len(words) - 1 != width[name]:
            raise MocapFormatError(
                path, no, f"bone {name!r} has {len(words) - 1} values, its dof lists {width[name]}"
            )
        seen.add(name)
        if width[name]:
            values[name].append(words[1:])
            lines_of[name].append(no)
    if frame_no is None:
        raise MocapFormatError(path, max(len(lines), 1), "empty motion: no frames")
    close_frame(len(lines))

    from .bvh import _to_float

    F = n_frames
    sk = asf.skeleton
    to_rad = math.pi / 180.0 if unit == "deg" else 1.0
    rotations = np.broadcast_to(np.eye(3), (F, sk.n_nodes, 3, 3)).copy()
    root_pos = np.broadcast_to(asf.root_position, (F, 3)).copy()
    for b in dof_bones:
        data = _to_float(path, values[b], lines_of[b], width[b])
        dof = asf.dofs[b]
        rot_k = [k for k, d in enumerate(dof) if d.startswith("r")]
        if b == "root":
            for k, d in enumerate(dof):
                if d.startswith("t"):
                    root_pos[:, "xyz".index(d[1])] = data[:, k]
        if rot_k:
            order = "".join(dof[k][1].upper() for k in rot_k)
            M = euler_to_matrix(data[:, rot_k[::-1]] * to_rad, order[::-1])
            C = asf.frames[b]
            rotations[:, asf.node_of[b]] = C @ M @ C.T
    return Motion(sk, rotations, root_pos, frame_time, None, name=Path(path).name)


def read_amc(
    path: str | os.PathLike[str],
    skeleton: str | os.PathLike[str] | AsfSkeleton | None = None,
    frame_time: float = 1 / 120,
) -> Motion:
    """Read an AMC motion with its ASF skeleton.

    Parameters
    ----------
    path : str or os.PathLike
    skeleton : path, AsfSkeleton or None
        The ASF file. ``None`` looks for ``<subject>.asf`` beside the AMC
        (``35_01.amc`` -> ``35.asf``, the CMU naming), else ``<stem>.asf``.
    frame_time : float
        Seconds per frame (AMC carries none; CMU used 120 fps).

    Returns
    -------
    Motion

    Raises
    ------
    MocapFormatError
        Also when no skeleton is given and none is found.

    Examples
    --------
    >>> m = read_amc("35_01.amc")  # doctest: +SKIP
    >>> m.n_frames  # doctest: +SKIP
    358
    """
    p = Path(path)
    if skeleton is None:
        candidates = [p.with_name(p.stem.split("_")[0] + ".asf"), p.with_suffix(".asf")]
        found = next((c for c in candidates if c.is_file()), None)
        if found is None:
            raise MocapFormatError(
                path, None, f"no ASF skeleton given and {candidates[0].name} not found beside it"
            )
        skeleton = found
    if isinstance(skeleton, AsfSkeleton):
        asf = skeleton
    else:
        if not Path(skeleton).is_file():
            raise MocapFormatError(skeleton, None, "ASF skeleton file not found")
        asf = read_asf(skeleton)
    return parse_amc(read_text(path), asf, os.fspath(path), frame_time)
