"""Format-independent skeleton: a tree of joints and end sites with rest offsets."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Skeleton", "ROTATION_CHANNELS", "POSITION_CHANNELS"]

ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A kinematic tree in BVH style: every node sits at a joint or an end site.

    Node 0 is the root. Nodes are stored parents-first (``parents[i] < i``).
    A node's rotation turns the segment(s) from it to its children. ASF/AMC
    skeletons are converted to this form on reading (one node at the proximal
    end of every ASF bone, an end-site node at the tip of every leaf bone), so
    the rest of the package never needs to know the source format.

    Parameters
    ----------
    names : sequence of str
        Unique node names. BVH end sites are named ``<parent>_End``, ASF leaf
        tips ``<bone>_end``.
    parents : array_like of int
        Parent index of each node, ``-1`` for the root only.
    offsets : array_like, shape (n_nodes, 3)
        Rest offset of each node from its parent, in the parent's frame (for
        the root: its rest position).
    end_site : array_like of bool
        True for end sites (leaves that carry no rotation).
    channels : sequence of tuple of str
        BVH channel names of each node as read (``()`` for end sites). Used as
        the preferred layout (rotation order) when writing BVH.
    units : str, optional
        Free-form description of the length unit.
    unit_mm : float, optional
        Millimetres per length unit when known. ``None`` (default) recognises
        the conventions of known rigs by their joint names (cgspeed CMU BVH,
        Bandai-Namco; see :func:`gkpca.mocap.rig.known_unit_mm`) and is
        ``None`` otherwise.

    Examples
    --------
    >>> sk = Skeleton(
    ...     names=["hip", "knee", "foot"],
    ...     parents=[-1, 0, 1],
    ...     offsets=[[0, 0, 0], [0, -4, 0], [0, -4, 0]],
    ...     end_site=[False, False, True],
    ...     channels=[("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation",
    ...                "Xrotation"), ("Zrotation", "Yrotation", "Xrotation"), ()],
    ... )
    >>> sk.n_nodes, sk.children(0)
    (3, (1,))
    """

    names: tuple[str, ...]
    parents: NDArray[np.int64]
    offsets: NDArray[np.float64]
    end_site: NDArray[np.bool_]
    channels: tuple[tuple[str, ...], ...]
    units: str = ""
    unit_mm: float | None = None
    _index: dict[str, int] = field(init=False, repr=False, compare=False)

    def __init__(
        self,
        names: Sequence[str],
        parents: ArrayLike,
        offsets: ArrayLike,
        end_site: ArrayLike,
        channels: Sequence[Sequence[str]],
        units: str = "",
        unit_mm: float | None = None,
    ) -> None:
        names_t = tuple(str(n) for n in names)
        par = np.asarray(parents, dtype=np.int64).reshape(-1)
        off = np.array(offsets, dtype=np.float64).reshape(-1, 3)
        end = np.asarray(end_site, dtype=bool).reshape(-1)
        chans = tuple(tuple(str(c) for c in ch) for ch in channels)
        n = len(names_t)
        if n == 0:
            raise ValueError("a skeleton needs at least a root node")
        if not (len(par) == len(off) == len(end) == len(chans) == n):
            raise ValueError("names, parents, offsets, end_site and channels differ in length")
        if len(set(names_t)) != n:
            dup = sorted({x for x in names_t if names_t.count(x) > 1})
            raise ValueError(f"duplicate node names: {dup}")
        if par[0] != -1 or np.any(par[1:] < 0) or np.any(par[1:] >= np.arange(1, n)):
            raise ValueError("parents must be -1 for node 0 only and precede their children")
        if np.any(end[par[1:]]):
            raise ValueError("an end site cannot have children")
        if not np.all(np.isfinite(off)):
            raise ValueError("offsets must be finite")
        for i, ch in enumerate(chans):
            bad = [c for c in ch if c not in ROTATION_CHANNELS + POSITION_CHANNELS]
            if bad:
                raise ValueError(f"node {names_t[i]!r}: unknown channels {bad}")
            if end[i] and ch:
                raise ValueError(f"end site {names_t[i]!r} cannot have channels")
        par.setflags(write=False)
        off.setflags(write=False)
        end.setflags(write=False)
        object.__setattr__(self, "names", names_t)
        object.__setattr__(self, "parents", par)
        object.__setattr__(self, "offsets", off)
        object.__setattr__(self, "end_site", end)
        object.__setattr__(self, "channels", chans)
        object.__setattr__(self, "units", units)
        if unit_mm is None:
            from .rig import known_unit_mm

            unit_mm = known_unit_mm(names_t)
        elif not (np.isfinite(unit_mm) and unit_mm > 0):
            raise ValueError(f"unit_mm must be positive, got {unit_mm!r}")
        object.__setattr__(self, "unit_mm", None if unit_mm is None else float(unit_mm))
        object.__setattr__(self, "_index", {nm: i for i, nm in enumerate(names_t)})

    @property
    def n_nodes(self) -> int:
        """Number of nodes (joints plus end sites)."""
        return len(self.names)

    @property
    def n_joints(self) -> int:
        """Number of joints (nodes that are not end sites), root included."""
        return int(np.count_nonzero(~self.end_site))

    @property
    def n_end_sites(self) -> int:
        """Number of end sites."""
        return int(np.count_nonzero(self.end_site))

    def index(self, name: str) -> int:
        """Index of the node called ``name`` (``KeyError`` if absent)."""
        return self._index[name]

    def children(self, i: int) -> tuple[int, ...]:
        """Indices of the children of node ``i``."""
        return tuple(int(c) for c in np.flatnonzero(self.parents == i))

    @property
    def bone_lengths(self) -> NDArray[np.float64]:
        """Rest length of the segment from each node's parent to it (0 for the root)."""
        lengths = np.linalg.norm(self.offsets, axis=1)
        lengths[0] = 0.0
        return lengths

    def rotation_order(self, i: int) -> str:
        """Rotation axes of node ``i`` as read, e.g. ``"ZYX"`` (``""`` if none)."""
        return "".join(c[0] for c in self.channels[i] if c in ROTATION_CHANNELS)

    def has_position_channels(self, i: int) -> bool:
        """Whether node ``i`` carries any position channel."""
        return any(c in POSITION_CHANNELS for c in self.channels[i])

    def same_structure(self, other: Skeleton) -> bool:
        """Whether ``other`` has the same node names and parents."""
        return self.names == other.names and bool(np.array_equal(self.parents, other.parents))

    def __repr__(self) -> str:
        return (
            f"Skeleton({self.n_joints} joints, {self.n_end_sites} end sites, "
            f"root={self.names[0]!r})"
        )
