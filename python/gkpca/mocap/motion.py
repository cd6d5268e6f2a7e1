"""The :class:`Motion` container: forward kinematics, pose vectors and back."""

from __future__ import annotations

import os
from functools import cached_property
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._bvh_write import write_bvh
from .rotations import best_rotation, matrix_to_euler, swing_rotation
from .skeleton import POSITION_CHANNELS, Skeleton

__all__ = ["Motion"]

Twist = Literal["original", "rest"]


def _readonly(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a.setflags(write=False)
    return a


class Motion:
    """A motion: a skeleton animated over frames.

    The state of every frame is the local rotation of every node (a rotation
    matrix, identity for end sites), the world position of the root and,
    optionally, per-frame local translations (for BVH joints that carry
    position channels). Everything else (world positions, pose vectors, BVH
    channels) is derived.

    Parameters
    ----------
    skeleton : Skeleton
    rotations : array_like, shape (n_frames, n_nodes, 3, 3)
        Local rotation of each node relative to its parent's frame; for the
        root, its world orientation.
    root_positions : array_like, shape (n_frames, 3)
        World position of the root (the root trajectory).
    frame_time : float
        Seconds per frame.
    translations : array_like, shape (n_frames, n_nodes, 3), optional
        Local translation of each node from its parent, per frame. ``None``
        (the usual case) means the skeleton's rest offsets in every frame.
    name : str, optional
        A label (the file name for loaded motions).
    reference_frame_dropped : bool, optional
        True when the reader dropped a leading reference pose (cgspeed BVH).
    reference_frame : Motion, optional
        The dropped reference pose itself (a 1-frame motion on the same
        skeleton), kept so outputs can put it back
        (:meth:`with_reference_frame`). Implies ``reference_frame_dropped``.
    root_node : int, optional
        Index of the body's root: the node whose world position and
        orientation are left out of :attr:`poses`. ``None`` (default) finds it:
        node 0, unless it is static (every channel constant over the take) with
        exactly one child joint, which then takes the role (repeatedly; see
        :func:`gkpca.mocap.rig.body_root`). Bandai-Namco: ``Hips`` under the
        static ``joint_Root``.

    Examples
    --------
    >>> from gkpca.mocap import procedural
    >>> m = procedural.walking(n_frames=30, seed=0)
    >>> m.n_frames, m.poses.shape
    (30, (30, 111))
    >>> m.pose_columns[:3]
    ['LHipJoint.x', 'LHipJoint.y', 'LHipJoint.z']
    """

    def __init__(
        self,
        skeleton: Skeleton,
        rotations: ArrayLike,
        root_positions: ArrayLike,
        frame_time: float,
        translations: ArrayLike | None = None,
        name: str = "",
        reference_frame_dropped: bool = False,
        *,
        reference_frame: Motion | None = None,
        root_node: int | None = None,
    ) -> None:
        rot = np.array(rotations, dtype=np.float64)
        root = np.array(root_positions, dtype=np.float64)
        n = skeleton.n_nodes
        if rot.ndim != 4 or rot.shape[1:] != (n, 3, 3):
            raise ValueError(f"rotations must have shape (n_frames, {n}, 3, 3), got {rot.shape}")
        if rot.shape[0] == 0:
            raise ValueError("a motion needs at least one frame")
        if root.shape != (rot.shape[0], 3):
            raise ValueError(
                f"root_positions must have shape ({rot.shape[0]}, 3), got {root.shape}"
            )
        if not (np.all(np.isfinite(rot)) and np.all(np.isfinite(root))):
            raise ValueError("rotations and root positions must be finite")
        ft = float(frame_time)
        if not (np.isfinite(ft) and ft > 0):
            raise ValueError(f"frame_time must be positive, got {frame_time!r}")
        tr: NDArray[np.float64] | None = None
        if translations is not None:
            tr = np.array(translations, dtype=np.float64)
            if tr.shape != (rot.shape[0], n, 3):
                raise ValueError(
                    f"translations must have shape ({rot.shape[0]}, {n}, 3), got {tr.shape}"
                )
            if not np.all(np.isfinite(tr)):
                raise ValueError("translations must be finite")
            tr = _readonly(tr)
        self.skeleton = skeleton
        self.rotations = _readonly(rot)
        self.root_positions = _readonly(root)
        self.frame_time = ft
        self.translations = tr
        self.name = name
        if reference_frame is not None:
            if reference_frame.n_frames != 1 or not reference_frame.skeleton.same_structure(
                skeleton
            ):
                raise ValueError("reference_frame must be one frame on the same skeleton")
            reference_frame_dropped = True
        self.reference_frame = reference_frame
        self.reference_frame_dropped = bool(reference_frame_dropped)
        if root_node is None:
            from .rig import body_root

            full = np.array(self.local_translations)
            full[:, 0] = self.root_positions
            root_node = body_root(skeleton.parents, skeleton.end_site, self.rotations, full)
        root_node = int(root_node)
        par = skeleton.parents
        chain = np.array_equal(par[1 : root_node + 1], np.arange(root_node)) and (
            np.count_nonzero(par < root_node) == root_node + 1
        )
        if not (0 <= root_node < n and chain) or skeleton.end_site[root_node]:
            raise ValueError(f"root_node {root_node} is not on the single-child chain from node 0")
        self.root_node = root_node

    # ------------------------------------------------------------------ basics
    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.rotations.shape[0])

    @property
    def fps(self) -> float:
        """Frames per second."""
        return 1.0 / self.frame_time

    def __len__(self) -> int:
        return self.n_frames

    def __repr__(self) -> str:
        label = f" {self.name!r}" if self.name else ""
        return (
            f"<Motion{label}: {self.n_frames} frames at {self.fps:g} fps, "
            f"{self.skeleton.n_joints} joints, {self.skeleton.n_end_sites} end sites>"
        )

    def __getitem__(self, frames: slice | ArrayLike) -> Motion:
        """A motion made of a subset of frames (``motion[10:20]``)."""
        idx = frames if isinstance(frames, slice) else np.asarray(frames)
        if isinstance(idx, np.ndarray) and idx.ndim == 0:
            idx = idx.reshape(1)
        return Motion(
            self.skeleton,
            self.rotations[idx],
            self.root_positions[idx],
            self.frame_time,
            None if self.translations is None else self.translations[idx],
            self.name,
            self.reference_frame_dropped,
            **self._carry(),
        )

    def _carry(self) -> dict[str, Any]:
        """Keyword arguments that derived motions inherit (reference frame, body root)."""
        return {"reference_frame": self.reference_frame, "root_node": self.root_node}

    @property
    def unit_mm(self) -> float | None:
        """Millimetres per length unit when known (``Skeleton.unit_mm``), else ``None``."""
        return self.skeleton.unit_mm

    @property
    def root_name(self) -> str:
        """Name of the body's root node (see ``root_node``)."""
        return self.skeleton.names[self.root_node]

    @property
    def local_translations(self) -> NDArray[np.float64]:
        """Local translation of each node per frame, shape (n_frames, n_nodes, 3)."""
        if self.translations is not None:
            return self.translations
        return np.broadcast_to(self.skeleton.offsets, (self.n_frames, self.skeleton.n_nodes, 3))

    # --------------------------------------------------------------- kinematics
    def _forward(self, with_root: bool) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World rotations and parent-relative vectors, shapes (F, n, 3, 3), (F, n, 3)."""
        par = self.skeleton.parents
        t = self.local_translations
        F, n = self.n_frames, self.skeleton.n_nodes
        W = np.empty((F, n, 3, 3))
        rel = np.zeros((F, n, 3))
        W[:, 0] = self.rotations[:, 0]
        b = 0 if with_root else self.root_node
        if not with_root:
            W[:, b] = np.eye(3)  # every node after the body root descends from it
        for i in range(b + 1, n):
            p = par[i]
            rel[:, i] = np.einsum("fij,fj->fi", W[:, p], t[:, i])
            W[:, i] = W[:, p] @ self.rotations[:, i]
        return W, rel

    @cached_property
    def positions(self) -> NDArray[np.float64]:
        """World positions of all nodes by forward kinematics, shape (n_frames, n_nodes, 3).

        Examples
        --------
        >>> from gkpca.mocap import procedural
        >>> m = procedural.walking(n_frames=5, seed=1)
        >>> bool((m.positions[:, 0] == m.root_positions).all())
        True
        """
        _, rel = self._forward(with_root=True)
        pos = np.empty_like(rel)
        pos[:, 0] = self.root_positions
        par = self.skeleton.parents
        for i in range(1, self.skeleton.n_nodes):
            pos[:, i] = pos[:, par[i]] + rel[:, i]
        return _readonly(pos)

    @cached_property
    def poses(self) -> NDArray[np.float64]:
        """Pose vectors in the seed's representation, shape (n_frames, 3 * (n_nodes - 1)).

        Row ``f`` holds, for every node but the root (joints and end sites, in
        skeleton order), the vector from its parent's position to its own,
        computed by forward kinematics with the root's translation removed
        and the root's orientation set to the identity. Vectors are in the
        skeleton's (root-aligned) axes and length unit. Column names are in
        :attr:`pose_columns`. With a static dummy root the body's root is
        its child (``root_node``): the nodes down to it contribute nothing,
        so neither the world trajectory nor the body's orientation is in a
        pose, whatever channels the joints carry.

        Examples
        --------
        >>> import numpy as np
        >>> from gkpca.mocap import procedural
        >>> m = procedural.walking(n_frames=4, seed=0)
        >>> lengths = np.linalg.norm(m.poses.reshape(4, -1, 3), axis=2)
        >>> bool(np.allclose(lengths, m.skeleton.bone_lengths[1:]))
        True
        """
        _, rel = self._forward(with_root=False)
        b = self.root_node
        return _readonly(np.ascontiguousarray(rel[:, b + 1 :].reshape(self.n_frames, -1)))

    @property
    def pose_nodes(self) -> NDArray[np.int64]:
        """Skeleton index of the node of each pose 3-block (all nodes after ``root_node``)."""
        return np.arange(self.root_node + 1, self.skeleton.n_nodes)

    @property
    def pose_parents(self) -> NDArray[np.int64]:
        """For each pose 3-block, the block of its parent node (``-1``: the body root)."""
        return self.skeleton.parents[self.pose_nodes] - (self.root_node + 1)

    @property
    def pose_columns(self) -> list[str]:
        """Names of the pose columns: ``"<node>.x"``, ``"<node>.y"``, ``"<node>.z"``."""
        names = self.skeleton.names
        return [f"{names[i]}.{c}" for i in self.pose_nodes for c in "xyz"]

    @property
    def n_pose_features(self) -> int:
        """Length of a pose vector, ``3 * (n_nodes - 1 - root_node)``."""
        return 3 * (self.skeleton.n_nodes - 1 - self.root_node)

    def pose_positions(self, poses: ArrayLike | None = None) -> NDArray[np.float64]:
        """Node positions relative to the body root, in its axes: shape (frames, blocks, 3).

        One row per pose 3-block (:attr:`pose_nodes`): the bone vectors summed
        down the tree from the body root. ``poses`` (default: this motion's
        :attr:`poses`) may be any pose vectors in this layout, e.g. de-noised
        ones, with any number of frames. Used by :mod:`gkpca.metrics`.

        Examples
        --------
        >>> import numpy as np
        >>> from gkpca.mocap import procedural
        >>> m = procedural.walking(n_frames=4, seed=0)
        >>> P = m.pose_positions()
        >>> world = m.positions[:, 1:] - m.positions[:, :1]  # same, rotated by the root
        >>> bool(np.allclose(np.linalg.norm(P, axis=2), np.linalg.norm(world, axis=2)))
        True
        """
        X = np.asarray(self.poses if poses is None else poses, dtype=np.float64)
        k = len(self.pose_nodes)
        if X.ndim != 2 or X.shape[1] != 3 * k:
            raise ValueError(f"poses must have shape (frames, {3 * k}), got {X.shape}")
        V = X.reshape(len(X), k, 3)
        P = np.empty_like(V)
        for j, p in enumerate(self.pose_parents):
            P[:, j] = V[:, j] if p < 0 else P[:, p] + V[:, j]
        return P

    # ------------------------------------------------------------ poses -> motion
    def with_poses(self, poses: ArrayLike, twist: Twist = "original") -> Motion:
        """Build a motion whose joint rotations reproduce the given pose vectors.

        Rotations are recovered joint by joint from the root down. For a joint
        whose child segments span two or more directions, the rotation is the
        least-squares (Kabsch) fit of its rest child offsets onto the target
        vectors. For a joint with a single child direction (a ball joint
        feeding a limb), the vector fixes the swing; the twist about the bone
        is not observable in that one vector, which is the seed's point: it
        only matters through the joints below, whose own rotations are then
        solved to place them, so every joint and end site lands where the pose
        puts it (up to bone length). The free twist is taken from ``twist``.
        Bone lengths are the skeleton's (the vectors' lengths are ignored),
        the root trajectory and root orientation are this motion's.

        Parameters
        ----------
        poses : array_like, shape (n_frames, n_pose_features)
            Pose vectors in the layout of :attr:`poses` (e.g. de-noised ones).
        twist : {"original", "rest"}
            Where the unobservable twist of single-child joints comes from:
            this motion's rotation (``"original"``, minimal change; a clean
            round trip then returns the same rotations) or the rest pose
            (``"rest"``: the smallest rotation from the rest direction, so the
            result depends on the poses only).

        Returns
        -------
        Motion

        Raises
        ------
        ValueError
            On a shape mismatch or non-finite values.

        Examples
        --------
        >>> import numpy as np
        >>> from gkpca.mocap import procedural
        >>> m = procedural.walking(n_frames=20, seed=0)
        >>> noisy = m.poses + np.random.default_rng(0).normal(0, 0.2, m.poses.shape)
        >>> fixed = m.with_poses(noisy)
        >>> bool(np.allclose(m.with_poses(m.poses).poses, m.poses))
        True
        """
        X = np.asarray(poses, dtype=np.float64)
        if X.shape != (self.n_frames, self.n_pose_features):
            raise ValueError(
                f"poses must have shape ({self.n_frames}, {self.n_pose_features}), got {X.shape}"
            )
        if not np.all(np.isfinite(X)):
            raise ValueError("poses contain NaN or infinite values")
        if twist not in ("original", "rest"):
            raise ValueError(f"twist must be 'original' or 'rest', got {twist!r}")
        sk = self.skeleton
        n, F = sk.n_nodes, self.n_frames
        b = self.root_node
        target = np.zeros((F, n, 3))
        target[:, b + 1 :] = X.reshape(F, n - 1 - b, 3)
        t = self.local_translations
        rest = sk.offsets
        scale = max(float(np.max(np.linalg.norm(rest[1:], axis=1), initial=0.0)), 1e-12)
        eye = np.broadcast_to(np.eye(3), (F, 3, 3))
        Q = np.array(self.rotations)
        W = np.empty((F, n, 3, 3))
        W[:, b] = np.eye(3)
        for j in range(b + 1, n):
            p = sk.parents[j]
            if not sk.end_site[j]:
                kids = [c for c in sk.children(j) if np.linalg.norm(rest[c]) > 1e-9 * scale]
                ref = self.rotations[:, j] if twist == "original" else eye
                Wp_T = np.swapaxes(W[:, p], 1, 2)
                if kids:
                    src = t[:, kids]  # (F, m, 3) in j's frame
                    dst = np.einsum("fij,fmj->fmi", Wp_T, target[:, kids])  # in parent frame
                    dirs = rest[kids] / np.linalg.norm(rest[kids], axis=1, keepdims=True)
                    spread = np.linalg.norm(np.cross(dirs[:, None], dirs[None, :]), axis=-1)
                    if spread.max() > 1e-6:
                        Q[:, j] = best_rotation(src, dst)
                    else:
                        sign = np.sign(dirs @ dirs[0])
                        s_eff = np.einsum("m,fmi->fi", sign, src)
                        d_eff = np.einsum("m,fmi->fi", sign, dst)
                        a = np.einsum("fij,fj->fi", ref, s_eff)
                        Q[:, j] = swing_rotation(a, d_eff) @ ref
                else:
                    Q[:, j] = ref
            W[:, j] = W[:, p] @ Q[:, j]
        Q[:, sk.end_site] = np.eye(3)
        return Motion(
            sk,
            Q,
            self.root_positions,
            self.frame_time,
            self.translations,
            self.name,
            self.reference_frame_dropped,
            **self._carry(),
        )

    # --------------------------------------------------------- reference frame
    def with_reference_frame(self) -> Motion:
        """This motion with its dropped reference frame back in front, unchanged.

        Outputs built from a loaded motion (de-noised, noisy) keep the input's
        frame count this way: the reader drops a cgspeed reference pose so
        that it is not treated as motion, and this puts it back as it was.
        Returns ``self`` when no reference frame was dropped.

        Examples
        --------
        >>> from gkpca.mocap import procedural
        >>> m = procedural.walking(n_frames=6, seed=0)
        >>> ref = m[:1]
        >>> cut = Motion(m.skeleton, m.rotations[1:], m.root_positions[1:], m.frame_time,
        ...              reference_frame=ref)
        >>> back = cut.with_reference_frame()
        >>> back.n_frames, back.reference_frame_dropped
        (6, False)
        """
        ref = self.reference_frame
        if ref is None:
            return self
        tr = None
        if self.translations is not None or ref.translations is not None:
            tr = np.concatenate([ref.local_translations, self.local_translations])
        return Motion(
            self.skeleton,
            np.concatenate([ref.rotations, self.rotations]),
            np.concatenate([ref.root_positions, self.root_positions]),
            self.frame_time,
            tr,
            self.name,
            False,
            root_node=self.root_node,
        )

    def reference_frame_summary(self) -> str:
        """One sentence on the reference frame, for command-line summaries.

        Examples
        --------
        >>> from gkpca.mocap import procedural
        >>> procedural.walking(n_frames=5).reference_frame_summary()
        'no reference frame: all 5 frames are motion'
        """
        if self.reference_frame is not None:
            return (
                "frame 1 is a synthetic reference pose: left out of the processing and "
                f"passed through unchanged ({self.n_frames} + 1 frames)"
            )
        if self.reference_frame_dropped:
            return f"the first frame was dropped as a reference pose ({self.n_frames} frames left)"
        return f"no reference frame: all {self.n_frames} frames are motion"

    # ----------------------------------------------------------------- BVH side
    def _write_layout(self) -> list[tuple[int, tuple[str, ...], str]]:
        """Per joint: (node index, position channels, rotation order) used for BVH output."""
        sk = self.skeleton
        layout: list[tuple[int, tuple[str, ...], str]] = []
        for i in range(sk.n_nodes):
            if sk.end_site[i]:
                continue
            pos = POSITION_CHANNELS if (i == 0 or sk.has_position_channels(i)) else ()
            order = sk.rotation_order(i)
            if sorted(order) != ["X", "Y", "Z"]:
                order = "ZYX"
            layout.append((i, pos, order))
        return layout

    @property
    def channel_names(self) -> list[str]:
        """Names ``"<node>.<channel>"`` of the columns of :attr:`channels`."""
        names = []
        for i, pos, order in self._write_layout():
            nm = self.skeleton.names[i]
            names += [f"{nm}.{c}" for c in pos] + [f"{nm}.{a}rotation" for a in order]
        return names

    @cached_property
    def channels(self) -> NDArray[np.float64]:
        """BVH channel values per frame (degrees, file length units), shape (n_frames, n_channels).

        This is the layout :meth:`save` writes: the root gets three position
        channels (absolute world position), joints keep their rotation order
        as read if it has three distinct axes (otherwise ``ZYX``), and joints
        with position channels keep them.
        """
        cols = []
        t = self.local_translations
        for i, pos, order in self._write_layout():
            if pos:
                cols.append(self.root_positions if i == 0 else t[:, i])
            cols.append(np.degrees(matrix_to_euler(self.rotations[:, i], order)))
        return _readonly(np.concatenate(cols, axis=1))

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the motion as a BVH file (atomically: temp file, then rename).

        Parameters
        ----------
        path : str or os.PathLike
            Output ``.bvh`` path.

        Examples
        --------
        >>> import tempfile, pathlib
        >>> from gkpca.mocap import procedural, load
        >>> m = procedural.walking(n_frames=10, seed=0)
        >>> with tempfile.TemporaryDirectory() as d:
        ...     m.save(pathlib.Path(d) / "walk.bvh")
        ...     load(pathlib.Path(d) / "walk.bvh").n_frames
        10
        """
        write_bvh(self, path)
