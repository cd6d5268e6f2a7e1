"""Procedural default motions on a CMU-like 31-joint skeleton.

The CMU files cannot ship with the project, so gkpca generates its own
default data: a walking cycle and boxing jabs, driven by joint-angle curves in
realistic ranges (hip flexion about -15..30 degrees, knee 0..60 in walking;
guard with elbows near 110 degrees and full extension in a jab), with seeded
variation of cadence, amplitudes, posture and punch timing.

The skeleton has the cgspeed BVH layout (``Hips`` + 30 joints, 7 end sites,
``Zrotation Yrotation Xrotation`` channels) with its own, rounded segment
lengths in CMU ASF length units (about 5.6 cm each). Axes: +Y up, +Z forward,
+X to the figure's left.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray

from .motion import Motion
from .rotations import axis_rotation
from .skeleton import Skeleton

__all__ = ["cmu_skeleton", "walking", "boxing", "generate", "MOTIONS"]

_ZYX = ("Zrotation", "Yrotation", "Xrotation")
_ROOT_CH = ("Xposition", "Yposition", "Zposition") + _ZYX

# name, parent, offset (rest T-pose). Designed for this project (not copied from CMU).
_LAYOUT: tuple[tuple[str, str | None, tuple[float, float, float]], ...] = (
    ("Hips", None, (0.0, 0.0, 0.0)),
    ("LHipJoint", "Hips", (0.0, 0.0, 0.0)),
    ("LeftUpLeg", "LHipJoint", (1.65, -1.85, 0.45)),
    ("LeftLeg", "LeftUpLeg", (0.6, -7.4, 0.0)),
    ("LeftFoot", "LeftLeg", (0.5, -7.7, 0.0)),
    ("LeftToeBase", "LeftFoot", (0.1, -0.6, 2.2)),
    ("LeftToeBase_End", "LeftToeBase", (0.0, 0.0, 1.1)),
    ("RHipJoint", "Hips", (0.0, 0.0, 0.0)),
    ("RightUpLeg", "RHipJoint", (-1.65, -1.85, 0.45)),
    ("RightLeg", "RightUpLeg", (-0.6, -7.4, 0.0)),
    ("RightFoot", "RightLeg", (-0.5, -7.7, 0.0)),
    ("RightToeBase", "RightFoot", (-0.1, -0.6, 2.2)),
    ("RightToeBase_End", "RightToeBase", (0.0, 0.0, 1.1)),
    ("LowerBack", "Hips", (0.0, 0.0, 0.0)),
    ("Spine", "LowerBack", (0.0, 2.0, -0.2)),
    ("Spine1", "Spine", (0.0, 2.0, 0.0)),
    ("Neck", "Spine1", (0.0, 2.0, 0.1)),
    ("Neck1", "Neck", (0.0, 1.7, 0.2)),
    ("Head", "Neck1", (0.0, 1.7, -0.2)),
    ("Head_End", "Head", (0.0, 1.75, -0.1)),
    ("LeftShoulder", "Spine1", (0.0, 2.0, 0.1)),
    ("LeftArm", "LeftShoulder", (3.3, 0.9, -0.4)),
    ("LeftForeArm", "LeftArm", (5.2, 0.0, 0.0)),
    ("LeftHand", "LeftForeArm", (3.6, 0.0, 0.0)),
    ("LeftFingerBase", "LeftHand", (1.8, 0.0, 0.0)),
    ("LeftHandIndex1", "LeftFingerBase", (0.5, 0.0, 0.0)),
    ("LeftHandIndex1_End", "LeftHandIndex1", (0.4, 0.0, 0.0)),
    ("LThumb", "LeftHand", (1.8, 0.0, 0.0)),
    ("LThumb_End", "LThumb", (0.4, 0.0, 0.4)),
    ("RightShoulder", "Spine1", (0.0, 2.0, 0.1)),
    ("RightArm", "RightShoulder", (-3.3, 0.9, -0.4)),
    ("RightForeArm", "RightArm", (-5.2, 0.0, 0.0)),
    ("RightHand", "RightForeArm", (-3.6, 0.0, 0.0)),
    ("RightFingerBase", "RightHand", (-1.8, 0.0, 0.0)),
    ("RightHandIndex1", "RightFingerBase", (-0.5, 0.0, 0.0)),
    ("RightHandIndex1_End", "RightHandIndex1", (-0.4, 0.0, 0.0)),
    ("RThumb", "RightHand", (-1.8, 0.0, 0.0)),
    ("RThumb_End", "RThumb", (-0.4, 0.0, 0.4)),
)


def cmu_skeleton() -> Skeleton:
    """The CMU-like skeleton of the procedural motions (31 joints, 7 end sites).

    Returns
    -------
    Skeleton

    Examples
    --------
    >>> sk = cmu_skeleton()
    >>> sk.n_joints, sk.n_end_sites, sk.names[0]
    (31, 7, 'Hips')
    """
    names = [n for n, _, _ in _LAYOUT]
    parents = [-1 if p is None else names.index(p) for _, p, _ in _LAYOUT]
    ends = [n.endswith("_End") for n in names]
    channels = [
        _ROOT_CH if p is None else (() if e else _ZYX)
        for (_, p, _), e in zip(_LAYOUT, ends, strict=True)
    ]
    return Skeleton(
        names,
        parents,
        [o for _, _, o in _LAYOUT],
        ends,
        channels,
        units="CMU ASF length unit (1/0.45 inch, about 5.64 cm)",
    )


def _R(axis: str, degrees: NDArray[np.float64] | float, n: int) -> NDArray[np.float64]:
    return axis_rotation(axis, np.broadcast_to(np.radians(degrees), (n,)))


def _bump(s: NDArray[np.float64], centre: float, width: float) -> NDArray[np.float64]:
    """Periodic bump in gait phase ``s`` (period 1), peak 1 at ``centre``."""
    return np.exp((np.cos(2 * np.pi * (s - centre)) - 1.0) / (2 * np.pi * width) ** 2)


def _smooth_noise(
    rng: np.random.Generator, t: NDArray[np.float64], lo: float, hi: float
) -> NDArray[np.float64]:
    """Smooth zero-mean signal of unit-ish amplitude from a few slow sinusoids."""
    f = rng.uniform(lo, hi, 3)
    ph = rng.uniform(0, 2 * np.pi, 3)
    return np.sin(2 * np.pi * f[:, None] * t[None, :] + ph[:, None]).sum(axis=0) / np.sqrt(1.5)


def _assemble(
    sk: Skeleton,
    local: dict[str, NDArray[np.float64]],
    root_pos: NDArray[np.float64],
    fps: float,
    name: str,
) -> Motion:
    F = root_pos.shape[0]
    rot = np.broadcast_to(np.eye(3), (F, sk.n_nodes, 3, 3)).copy()
    for nm, R in local.items():
        rot[:, sk.index(nm)] = R
    return Motion(sk, rot, root_pos, 1.0 / fps, name=name)


def _ground(
    sk: Skeleton, local: dict[str, NDArray[np.float64]], root_pos: NDArray[np.float64]
) -> float:
    """Height that puts the lowest foot point of the mean frame on y = 0."""
    probe = _assemble(sk, local, root_pos, 120.0, "")
    feet = [
        sk.index(n)
        for n in (
            "LeftToeBase",
            "LeftToeBase_End",
            "RightToeBase",
            "RightToeBase_End",
            "LeftFoot",
            "RightFoot",
        )
    ]
    low = probe.positions[:, feet, 1].min(axis=1)
    return float(-np.median(low))


def _check(n_frames: int, fps: float) -> None:
    if int(n_frames) != n_frames or n_frames < 1:
        raise ValueError(f"n_frames must be a positive integer, got {n_frames!r}")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps!r}")


def walking(n_frames: int = 480, seed: int = 0, fps: float = 120.0) -> Motion:
    """A procedural walk along +Z on :func:`cmu_skeleton`.

    Gait-phase driven joint-angle curves: hip flexion/extension (about +30 to
    -14 degrees), knee with the loading-response and swing peaks (about 15 and
    60 degrees), ankle and toe roll-off, pelvis rotation and obliquity,
    counter-rotating thorax, arm swing opposite to the legs with elbow flexion.
    ``seed`` varies cadence (0.85-1.0 strides/s), stride length, amplitudes,
    posture and slow cycle-to-cycle modulation.

    Parameters
    ----------
    n_frames : int
    seed : int
    fps : float
        Frame rate (CMU: 120).

    Returns
    -------
    Motion

    Examples
    --------
    >>> m = walking(n_frames=240, seed=1)
    >>> m.n_frames, m.poses.shape
    (240, (240, 111))
    >>> bool(m.root_positions[-1, 2] > m.root_positions[0, 2])  # walks forward
    True
    """
    _check(n_frames, fps)
    rng = np.random.default_rng(seed)
    F = int(n_frames)
    t = np.arange(F) / fps
    freq = rng.uniform(0.85, 1.0)
    stride = rng.uniform(22.0, 26.0)
    gain = rng.uniform(0.88, 1.12, 8)
    mod = 1.0 + 0.05 * _smooth_noise(rng, t, 0.05, 0.3)
    phase0 = rng.uniform(0, 1)
    arm_abd = rng.uniform(74, 82)
    lean = rng.uniform(0, 4)
    s = freq * t + phase0 + 0.01 * _smooth_noise(rng, t, 0.1, 0.3)

    local: dict[str, NDArray[np.float64]] = {}
    for side, sgn, sp in (("Left", 1.0, s), ("Right", -1.0, s + 0.5)):
        c = np.cos(2 * np.pi * sp)
        hip = (8 + 22 * gain[0] * c) * mod
        abd = 3 * gain[1] * np.cos(2 * np.pi * sp + 0.4)
        knee = (
            4 + 14 * gain[2] * _bump(sp, 0.15, 0.06) + 56 * gain[3] * _bump(sp, 0.72, 0.09)
        ) * mod
        ankle = (
            8 * _bump(sp, 0.4, 0.1)
            - 16 * gain[4] * _bump(sp, 0.62, 0.05)
            - 4 * _bump(sp, 0.03, 0.04)
        )
        toe = 25 * _bump(sp, 0.56, 0.05)
        local[f"{side}UpLeg"] = _R("X", -hip, F) @ _R("Z", sgn * abd, F) @ _R("Y", sgn * 4 * c, F)
        local[f"{side}Leg"] = _R("X", knee, F)
        local[f"{side}Foot"] = _R("X", -ankle, F)
        local[f"{side}ToeBase"] = _R("X", -toe, F)
        # arm swing opposite to the same-side leg; more elbow flexion when forward
        swing = (4 - 18 * gain[5] * c) * mod
        elbow = 16 + 14 * gain[6] * (1 - c) / 2
        local[f"{side}Shoulder"] = _R("Z", -sgn * 2 * np.cos(4 * np.pi * sp), F)
        local[f"{side}Arm"] = _R("X", -swing, F) @ _R("Z", -sgn * arm_abd, F)
        local[f"{side}ForeArm"] = _R("Y", -sgn * elbow, F)
        local[f"{side}Hand"] = _R("Z", -sgn * 6, F) @ _R("X", 4 * c, F)
        local[f"{side}FingerBase"] = _R("Z", -sgn * 10, F)
    pelvis = 6 * gain[7] * np.sin(2 * np.pi * s)
    local["Hips"] = (
        _R("Y", pelvis, F)
        @ _R("Z", 3 * np.cos(2 * np.pi * s), F)
        @ _R("X", 2 + np.cos(4 * np.pi * s), F)
    )
    local["LowerBack"] = _R("X", lean, F) @ _R("Y", -0.3 * pelvis, F)
    local["Spine1"] = _R("Y", -0.9 * pelvis, F) @ _R("X", 1.5 * np.cos(4 * np.pi * s), F)
    local["Neck"] = _R("X", -lean / 2, F) @ _R("Y", 0.2 * pelvis, F)
    local["Head"] = _R("X", -1.5 * np.cos(4 * np.pi * s), F)

    root = np.zeros((F, 3))
    root[:, 0] = 0.35 * np.sin(2 * np.pi * s)
    root[:, 1] = 0.28 * np.cos(4 * np.pi * (s - 0.1))
    root[:, 2] = stride * freq * t
    root[:, 1] += _ground(cmu_skeleton(), local, root)
    return _assemble(cmu_skeleton(), local, root, fps, f"walking(seed={seed})")


def _punch_profile(
    t: NDArray[np.float64], starts: list[float], rng: np.random.Generator
) -> NDArray[np.float64]:
    """Sum of fast-out, slow-back bumps in [0, 1] starting at ``starts``."""
    p = np.zeros_like(t)
    for t0 in starts:
        out, hold, back = rng.uniform(0.11, 0.16), rng.uniform(0.02, 0.06), rng.uniform(0.18, 0.26)
        u = np.clip((t - t0) / out, 0, 1)
        v = np.clip((t - t0 - out - hold) / back, 0, 1)
        p += (u * u * (3 - 2 * u)) * (1 - v * v * (3 - 2 * v))
    return np.clip(p, 0, 1)


def boxing(n_frames: int = 480, seed: int = 0, fps: float = 120.0) -> Motion:
    """Procedural boxing: an orthodox guard with seeded jabs and crosses.

    Bouncing stance (knees about 20-28 degrees), guard with elbows flexed
    about 110 degrees and fists near the chin; a jab takes the left upper arm
    to horizontal and the elbow to nearly straight in about 0.13 s and back in
    about 0.2 s; crosses do the same on the right with a torso turn. Punch times
    and kinds (about 70 % jabs, some doubles) come from ``seed``.

    Parameters
    ----------
    n_frames : int
    seed : int
    fps : float

    Returns
    -------
    Motion

    Examples
    --------
    >>> m = boxing(n_frames=240, seed=2)
    >>> m.poses.shape
    (240, 111)
    """
    _check(n_frames, fps)
    rng = np.random.default_rng(seed)
    F = int(n_frames)
    t = np.arange(F) / fps
    duration = F / fps
    jabs: list[float] = []
    crosses: list[float] = []
    tt = rng.uniform(0.1, 0.5)
    while tt < duration:
        kind = rng.uniform()
        if kind < 0.55:
            jabs.append(tt)
        elif kind < 0.7:
            jabs += [tt, tt + rng.uniform(0.3, 0.4)]
            tt += 0.35
        else:
            crosses.append(tt)
        tt += rng.uniform(0.55, 1.2)
    pj = _punch_profile(t, jabs, rng)
    pc = _punch_profile(t, crosses, rng)
    bounce_f = rng.uniform(1.8, 2.4)
    bounce = np.sin(2 * np.pi * bounce_f * t + rng.uniform(0, 2 * np.pi))
    guard_flex = rng.uniform(35, 45)
    guard_elbow = rng.uniform(105, 118)
    sway = _smooth_noise(rng, t, 0.1, 0.4)

    local: dict[str, NDArray[np.float64]] = {}
    knee = 24 + 4 * bounce
    for side, sgn, hip0 in (("Left", 1.0, 18.0), ("Right", -1.0, -8.0)):
        local[f"{side}UpLeg"] = _R("X", -(hip0 + knee / 2), F) @ _R("Z", sgn * 7, F)
        local[f"{side}Leg"] = _R("X", knee, F)
        local[f"{side}Foot"] = _R("X", knee / 2 - 6, F)
    for side, sgn, p in (("Left", 1.0, pj), ("Right", -1.0, pc)):
        flex = guard_flex + (86 - guard_flex) * p + 3 * sway
        abd = 66 + 18 * p
        elbow = guard_elbow + (6 - guard_elbow) * p
        local[f"{side}Shoulder"] = _R("Y", -sgn * 8 * p, F)
        local[f"{side}Arm"] = _R("X", -flex, F) @ _R("Z", -sgn * abd, F) @ _R("X", 35 * (1 - p), F)
        local[f"{side}ForeArm"] = _R("Y", -sgn * elbow, F)
        local[f"{side}Hand"] = _R("Z", -sgn * 10, F)
        local[f"{side}FingerBase"] = _R("Z", -sgn * 70, F)
        local[f"{side}HandIndex1"] = _R("Z", -sgn * 80, F)
    turn = 12 * pj - 22 * pc + 4 * sway
    local["Hips"] = _R("Y", -20 + 0.4 * turn, F) @ _R("X", 8, F)
    local["LowerBack"] = _R("Y", 0.3 * turn, F) @ _R("X", 6, F)
    local["Spine1"] = _R("Y", 0.3 * turn, F) @ _R("X", 4 + 2 * bounce, F)
    local["Neck"] = _R("Y", 20 - 0.6 * turn, F) @ _R("X", -6, F)
    local["Head"] = _R("X", 10, F)

    root = np.zeros((F, 3))
    root[:, 0] = 0.8 * _smooth_noise(rng, t, 0.05, 0.2)
    root[:, 1] = 0.3 * bounce
    root[:, 2] = 0.8 * _smooth_noise(rng, t, 0.05, 0.2) + 1.5 * (pj + pc)
    root[:, 1] += _ground(cmu_skeleton(), local, root)
    return _assemble(cmu_skeleton(), local, root, fps, f"boxing(seed={seed})")


MOTIONS: Mapping[str, Callable[..., Motion]] = MappingProxyType(
    {"walking": walking, "boxing": boxing}
)


def generate(kind: str, n_frames: int = 480, seed: int = 0, fps: float = 120.0) -> Motion:
    """Generate a procedural motion by name (``"walking"`` or ``"boxing"``).

    Parameters
    ----------
    kind : {"walking", "boxing"}
        Also accepts the short forms ``"walk"`` and ``"box"``.
    n_frames, seed, fps
        As for :func:`walking`.

    Returns
    -------
    Motion

    Examples
    --------
    >>> generate("walk", n_frames=10).n_frames
    10
    """
    key = {"walk": "walking", "box": "boxing"}.get(kind, kind)
    if key not in MOTIONS:
        raise ValueError(f"unknown procedural motion {kind!r}; choose from {sorted(MOTIONS)}")
    return MOTIONS[key](n_frames=n_frames, seed=seed, fps=fps)
