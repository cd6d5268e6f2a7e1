"""The skeleton a model was fitted on, stored in its file and compared with the motions it
de-noises (``gkpca fit`` records it, ``gkpca denoise`` checks it).

Names are compared without regard to case: an ASF's end sites are ``bone_end`` and a BVH's
``parent_End``, so a take read from AMC and written as BVH (``gkpca noise``) keeps its
skeleton. A rig with two joints whose names differ only in case is compared exactly.

A model stores ``motion_info_`` = ``{"joint_names": [...], "fps": f, "units": u}`` (the joints
of the pose vector in order, the frame rate, the length unit; each may be ``None``), written to
the model file's ``motion`` header entry by ``est.save`` when set. ``gkpca denoise`` refuses an
input whose joint names differ from the model's, naming the first difference; a length-unit
mismatch is refused too, a frame-rate mismatch is reported. ``--map-joints OLD=NEW,...``
renames the input's joints first (and the columns are reordered when the names then match the
model's in another order); ``--ignore-skeleton`` skips the check.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["motion_info", "parse_joint_map", "match_skeleton"]


def pose_joint_names(motion: Any) -> list[str]:
    """The joints of ``motion``'s pose vector, in order (from its ``pose_columns``)."""
    cols = list(motion.pose_columns)
    return [c.rsplit(".", 1)[0] for c in cols[::3]]


def motion_info(motion: Any) -> dict[str, Any]:
    """The description of ``motion``'s skeleton to store with a model fitted on it.

    Examples
    --------
    >>> from gkpca.mocap import procedural
    >>> info = motion_info(procedural.walking(n_frames=4, seed=0))
    >>> sorted(info), info["fps"] > 0
    (['fps', 'joint_names', 'units'], True)
    """
    units = getattr(motion.skeleton, "units", "") or None
    return {
        "joint_names": pose_joint_names(motion),
        "fps": float(motion.fps),
        "units": units,
    }


def parse_joint_map(spec: str | None) -> dict[str, str]:
    """``"a=b,c=d"`` -> ``{"a": "b", "c": "d"}`` (input joint -> model joint).

    Examples
    --------
    >>> parse_joint_map("LeftUpLeg=lfemur, RightUpLeg=rfemur")
    {'LeftUpLeg': 'lfemur', 'RightUpLeg': 'rfemur'}
    """
    out: dict[str, str] = {}
    if not spec:
        return out
    for item in spec.split(","):
        item = item.strip()
        if not item:
            continue
        old, sep, new = item.partition("=")
        if not sep or not old.strip() or not new.strip():
            raise ValueError(f"--map-joints: expected OLD=NEW, got {item!r}")
        out[old.strip()] = new.strip()
    return out


def match_skeleton(
    model_info: dict[str, Any] | None,
    motion: Any,
    model_name: str,
    input_name: str,
    joint_map: dict[str, str] | None = None,
) -> tuple[NDArray[np.int64] | None, list[str]]:
    """Compare a model's stored skeleton with ``motion``'s.

    Returns ``(order, notes)``: ``order`` is ``None`` when the pose columns already match, else
    the input columns in the model's order; ``notes`` are warnings (frame rate). Raises
    ``ValueError`` naming the first differing joint, or a unit mismatch.

    Examples
    --------
    >>> from gkpca.mocap import procedural
    >>> m = procedural.walking(n_frames=4, seed=0)
    >>> match_skeleton(motion_info(m), m, "model", "input")
    (None, [])
    """
    if not model_info or model_info.get("joint_names") is None:
        return None, []
    want = list(model_info["joint_names"])
    have = pose_joint_names(motion)
    mapping = joint_map or {}
    unknown = sorted(set(mapping) - set(have))
    if unknown:
        raise ValueError(f"--map-joints names {unknown[0]!r}, not a joint of {input_name}")
    mapped = [mapping.get(n, n) for n in have]
    # without case, unless that makes two joints of either rig one
    key = _name_key(want, mapped)
    want_k, mapped_k = [key(n) for n in want], [key(n) for n in mapped]
    order = None
    if mapped_k != want_k:
        if sorted(mapped_k) == sorted(want_k) and len(set(mapped_k)) == len(mapped_k):
            pos = {n: i for i, n in enumerate(mapped_k)}
            joints = [pos[n] for n in want_k]
            order = np.array([3 * j + c for j in joints for c in range(3)], dtype=np.int64)
        else:
            missing = [n for n, k in zip(want, want_k, strict=True) if k not in set(mapped_k)]
            extra = [n for n, k in zip(mapped, mapped_k, strict=True) if k not in set(want_k)]
            first = next(
                (i for i, (a, b) in enumerate(zip(want_k, mapped_k, strict=False)) if a != b),
                min(len(want), len(mapped)),
            )
            got = mapped[first] if first < len(mapped) else "(none)"
            exp = want[first] if first < len(want) else "(none)"
            raise ValueError(
                f"{input_name} has another skeleton than model {model_name}: pose joint "
                f"{first} is {got!r}, the model's is {exp!r} ({len(mapped)} joints against "
                f"{len(want)}; missing {missing[:3]}, unknown {extra[:3]}); rename joints "
                "with --map-joints OLD=NEW,... or skip the check with --ignore-skeleton"
            )
    notes: list[str] = []
    units_m = model_info.get("units")
    units_i = getattr(motion.skeleton, "units", "") or None
    if units_m and units_i and units_m != units_i:
        raise ValueError(
            f"{input_name} is in {units_i!r}, model {model_name} was fitted in {units_m!r}; "
            "skip the check with --ignore-skeleton"
        )
    fps_m = model_info.get("fps")
    if fps_m and abs(float(motion.fps) - fps_m) > 0.01 * fps_m:
        notes.append(
            f"{input_name} runs at {motion.fps:g} fps, model {model_name} was fitted at "
            f"{fps_m:g} fps"
        )
    return order, notes


def _name_key(*rigs: list[str]) -> Any:
    """``str.casefold`` when no rig has two names that only differ in case, else the names
    as they are.

    Examples
    --------
    >>> _name_key(["lfemur_end"], ["lfemur_End"])("lfemur_End")
    'lfemur_end'
    >>> _name_key(["a", "A"], ["a", "A"])("A")
    'A'
    """
    if all(len({n.casefold() for n in r}) == len(set(r)) for r in rigs):
        return str.casefold
    return lambda n: n


def parents_in_order(parents: Any, order: NDArray[np.int64] | None) -> NDArray[np.int64]:
    """A rig's ``parents`` (per pose joint, ``-1``: none) for the pose columns taken in
    ``order`` (:func:`match_skeleton`'s, ``None``: as they are): each joint's parent named by
    its new place.

    Examples
    --------
    >>> import numpy as np
    >>> order = np.array([3, 4, 5, 0, 1, 2, 6, 7, 8])  # the first two joints swapped
    >>> parents_in_order([-1, 0, 1], order).tolist()
    [1, -1, 0]
    """
    p = np.asarray(parents, dtype=np.int64)
    if order is None:
        return p
    src = np.asarray(order)[::3] // 3  # the input joint at every new place
    par = p[src]
    return np.where(par < 0, -1, np.argsort(src)[par])
