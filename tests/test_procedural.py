"""Procedural default motions: determinism, skeleton, and joint angles in realistic ranges."""

from __future__ import annotations

import numpy as np
import pytest

from gkpca.mocap import procedural

UNIT_M = 2.54 / 100 / 0.45  # one CMU ASF length unit in metres


def _angle(m, a, b, c):
    """Angle (degrees) at joint b between segments b->a and b->c, per frame."""
    P = m.positions
    sk = m.skeleton
    u = P[:, sk.index(a)] - P[:, sk.index(b)]
    v = P[:, sk.index(c)] - P[:, sk.index(b)]
    cos = np.sum(u * v, 1) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1)
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


@pytest.fixture(scope="module")
def walk():
    return procedural.walking(n_frames=480, seed=0)


@pytest.fixture(scope="module")
def box():
    return procedural.boxing(n_frames=720, seed=0)


def test_skeleton_is_cmu_like():
    sk = procedural.cmu_skeleton()
    assert sk.n_joints == 31 and sk.n_end_sites == 7
    assert sk.names[0] == "Hips" and "LeftUpLeg" in sk.names and "RThumb" in sk.names
    # left/right symmetric segment lengths
    for name in sk.names:
        if name.startswith("Left"):
            assert sk.bone_lengths[sk.index(name)] == pytest.approx(
                sk.bone_lengths[sk.index("Right" + name[4:])]
            )
    height = sk.bone_lengths[
        [
            sk.index(n)
            for n in ("LeftLeg", "LeftFoot", "Spine", "Spine1", "Neck", "Neck1", "Head", "Head_End")
        ]
    ].sum()
    assert 1.4 < height * UNIT_M < 2.0  # an adult's standing height, roughly


@pytest.mark.parametrize("kind", ["walking", "boxing"])
def test_seeded_and_deterministic(kind):
    a = procedural.generate(kind, n_frames=100, seed=7)
    b = procedural.generate(kind, n_frames=100, seed=7)
    c = procedural.generate(kind, n_frames=100, seed=8)
    assert np.array_equal(a.poses, b.poses)
    assert not np.allclose(a.poses, c.poses)
    assert a.poses.shape == (100, 111) and np.all(np.isfinite(a.poses))
    lengths = np.linalg.norm(a.poses.reshape(100, -1, 3), axis=2)
    assert np.allclose(lengths, a.skeleton.bone_lengths[1:])


def test_walking_gait_ranges(walk):
    knee = 180 - _angle(walk, "LeftUpLeg", "LeftLeg", "LeftFoot")  # flexion
    assert knee.min() > -2 and 45 < knee.max() < 80
    # hip flexion: thigh direction relative to the pelvis' vertical, in the sagittal plane
    P = walk.positions
    sk = walk.skeleton
    thigh = P[:, sk.index("LeftLeg")] - P[:, sk.index("LeftUpLeg")]
    hip = np.degrees(np.arctan2(thigh[:, 2], -thigh[:, 1]))
    assert 15 < hip.max() < 45 and -30 < hip.min() < -5
    # walks forward at a human speed, feet touch the ground
    speed = (
        (walk.root_positions[-1, 2] - walk.root_positions[0, 2])
        * UNIT_M
        / (walk.n_frames * walk.frame_time)
    )
    assert 0.8 < speed < 2.0
    feet = P[:, [sk.index("LeftToeBase_End"), sk.index("RightToeBase_End")], 1].min(axis=1)
    assert np.median(np.abs(feet)) < 0.5
    # the legs alternate: left and right knee flexion are half a cycle apart
    right = 180 - _angle(walk, "RightUpLeg", "RightLeg", "RightFoot")
    assert np.corrcoef(knee, right)[0, 1] < 0.3


def test_walking_is_periodic(walk):
    X = walk.poses - walk.poses.mean(axis=0)
    ac = np.array([np.mean(np.sum(X[:-k] * X[k:], 1)) for k in range(40, 200)]) / np.mean(
        np.sum(X * X, 1)
    )
    period = 40 + int(np.argmax(ac))
    assert 100 < period < 150  # 0.85-1.0 strides/s at 120 fps
    assert ac.max() > 0.8


def test_boxing_guard_and_jabs(box):
    elbow = _angle(box, "LeftArm", "LeftForeArm", "LeftHand")
    assert np.percentile(elbow, 25) < 90  # mostly in guard: elbow well bent
    assert elbow.max() > 160  # jabs extend the arm
    P = box.positions
    sk = box.skeleton
    reach = P[:, sk.index("LeftHand"), 2] - P[:, 0, 2]
    assert reach.max() - np.median(reach) > 3.0
    right = _angle(box, "RightArm", "RightForeArm", "RightHand")
    assert right.max() > 150  # crosses too
    drift = np.linalg.norm(box.root_positions[:, [0, 2]] - box.root_positions[0, [0, 2]], axis=1)
    assert drift.max() * UNIT_M < 0.6  # stays roughly in place


def test_bad_arguments():
    with pytest.raises(ValueError):
        procedural.walking(n_frames=0)
    with pytest.raises(ValueError):
        procedural.boxing(fps=-1)
    with pytest.raises(ValueError, match="unknown procedural"):
        procedural.generate("dancing")
