"""The :class:`Motion` container: forward kinematics, pose vectors and back."""

from __future__ import annotations

import os
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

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
        self.reference_frame_dropped = bool(reference_frame_dropped)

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
        )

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
        W[:, 0] = self.rotations[:, 0] if with_root else np.eye(3)
        for i in range(1, n):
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
        :attr:`pose_columns`.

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
        return _readonly(np.ascontiguousarray(rel[:, 1:].reshape(self.n_frames, -1)))

    @property
    def pose_columns(self) -> list[str]:
        """Names of the pose columns: ``"<node>.x"``, ``"<node>.y"``, ``"<node>.z"``."""
        return [f"{nm}.{c}" for nm in self.skeleton.names[1:] for c in "xyz"]

    @property
    def n_pose_features(self) -> int:
        """Length of a pose vector, ``3 * (n_nodes - 1)``."""
        return 3 * (self.skeleton.n_nodes - 1)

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
        target = np.zeros((F, n, 3))
        target[:, 1:] = X.reshape(F, n - 1, 3)
        t = self.local_translations
        rest = sk.offsets
        scale = max(float(np.max(np.linalg.norm(rest[1:], axis=1), initial=0.0)), 1e-12)
        eye = np.broadcast_to(np.eye(3), (F, 3, 3))
        Q = np.array(self.rotations)
        W = np.empty((F, n, 3, 3))
        W[:, 0] = np.eye(3)
        for j in range(1, n):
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
        )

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
        from .bvh import write_bvh

        write_bvh(self, path)
