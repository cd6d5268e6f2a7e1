"""poses -> with_poses -> save -> load round trips: random skeletons, procedural and CMU motion."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gkpca.mocap import Motion, Skeleton, load, procedural
from gkpca.mocap.bvh import parse_bvh
from gkpca.mocap.rotations import best_rotation, euler_to_matrix, matrix_to_euler, swing_rotation
from mocap_helpers import cmu_path, tiny_bvh_text

ORDERS = ["".join(p) for p in itertools.permutations("XYZ")]
SLOW = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _relative_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


@st.composite
def random_motions(draw):
    """A random tree (depth-first order, some zero and collinear offsets) with random rotations."""
    n = draw(st.integers(2, 12))
    parents = [-1]
    stack = [0]
    for i in range(1, n):
        depth = draw(st.integers(0, len(stack) - 1))
        parents.append(stack[depth])
        del stack[depth + 1 :]
        stack.append(i)
    has_child = {p for p in parents if p >= 0}
    ends = [i not in has_child and i > 0 and draw(st.booleans()) for i in range(n)]
    coords = st.integers(-3, 3).map(float)
    offsets = [draw(st.tuples(coords, coords, coords)) for _ in range(n)]
    channels = []
    for i in range(n):
        if ends[i]:
            channels.append(())
            continue
        order = draw(st.sampled_from(ORDERS))
        rot = tuple(f"{a}rotation" for a in order)
        channels.append(("Xposition", "Yposition", "Zposition") + rot if i == 0 else rot)
    names = [f"j{i}" if not ends[i] else f"j{parents[i]}_End" for i in range(n)]
    if len(set(names)) != n:
        names = [f"n{i}" for i in range(n)]
    sk = Skeleton(names, parents, offsets, ends, channels)
    frames = draw(st.integers(1, 5))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(frames, n, 4))
    q /= np.linalg.norm(q, axis=2, keepdims=True)
    w, x, y, z = np.moveaxis(q, 2, 0)
    R = np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )
    R[:, np.array(ends)] = np.eye(3)
    return Motion(sk, R, rng.normal(size=(frames, 3)) * 10, 1 / 30)


@SLOW
@given(m=random_motions(), twist=st.sampled_from(["original", "rest"]))
def test_with_poses_reproduces_poses_on_random_skeletons(m, twist):
    back = m.with_poses(m.poses, twist=twist)
    assert _relative_error(back.poses, m.poses) < 1e-9 if np.abs(m.poses).max() > 0 else True
    assert np.allclose(back.root_positions, m.root_positions)
    assert np.allclose(back.rotations[:, 0], m.rotations[:, 0])
    if twist == "original":
        # every rotation that the poses determine comes back; the rest are kept as they were
        assert np.allclose(back.positions, m.positions, atol=1e-9)


@SLOW
@given(m=random_motions())
def test_save_load_round_trip_on_random_skeletons(m, tmp_path_factory):
    path = tmp_path_factory.mktemp("rt") / "m.bvh"
    m.with_poses(m.poses).save(path)
    again = load(path, drop_reference_frame=False)
    assert again.n_frames == m.n_frames
    assert again.skeleton.n_nodes == m.skeleton.n_nodes
    scale = max(np.abs(m.poses).max(), 1.0)
    assert np.abs(again.poses - m.poses).max() < 1e-6 * scale
    assert np.allclose(again.root_positions, m.root_positions, atol=1e-6)
    assert again.frame_time == pytest.approx(m.frame_time, rel=1e-8)


@SLOW
@given(m=random_motions(), std=st.floats(0.01, 2.0))
def test_with_poses_projects_onto_the_skeleton(m, std):
    """Noisy poses come back with the skeleton's bone lengths; projecting twice changes nothing."""
    rng = np.random.default_rng(0)
    noisy = m.poses + rng.normal(0, std, m.poses.shape)
    once = m.with_poses(noisy)
    lengths = np.linalg.norm(once.poses.reshape(m.n_frames, -1, 3), axis=2)
    assert np.allclose(lengths, m.skeleton.bone_lengths[1:], atol=1e-9)
    twice = once.with_poses(once.poses)
    assert np.allclose(twice.poses, once.poses, atol=1e-8)


def test_noisy_projection_is_closer_to_clean_than_the_noise():
    clean = procedural.walking(n_frames=120, seed=3)
    rng = np.random.default_rng(1)
    noisy = clean.poses + rng.normal(0, 0.3, clean.poses.shape)
    fixed = clean.with_poses(noisy).poses
    assert np.mean((fixed - clean.poses) ** 2) < np.mean((noisy - clean.poses) ** 2)


@pytest.mark.parametrize("kind", ["walking", "boxing"])
@pytest.mark.parametrize("twist", ["original", "rest"])
def test_procedural_file_round_trip(tmp_path, kind, twist):
    m = procedural.generate(kind, n_frames=90, seed=2)
    path = tmp_path / f"{kind}.bvh"
    m.with_poses(m.poses, twist=twist).save(path)
    again = load(path)
    assert not again.reference_frame_dropped
    assert _relative_error(again.poses, m.poses) < 1e-6
    assert np.allclose(again.positions, m.positions, atol=1e-5)
    assert again.pose_columns == m.pose_columns


def test_tiny_bvh_with_position_channels_round_trip(tmp_path):
    m = parse_bvh(tiny_bvh_text(6, seed=9))
    assert m.translations is not None
    path = tmp_path / "tiny.bvh"
    m.with_poses(m.poses).save(path)
    again = load(path, drop_reference_frame=False)
    assert _relative_error(again.poses, m.poses) < 1e-6
    # the rotation orders of the source are kept where they are complete
    assert again.skeleton.channels[m.skeleton.index("thigh")] == (
        "Xrotation",
        "Yrotation",
        "Zrotation",
    )


def test_with_poses_rejects_bad_input():
    m = procedural.walking(n_frames=5)
    with pytest.raises(ValueError, match="shape"):
        m.with_poses(m.poses[:, :-3])
    with pytest.raises(ValueError, match="shape"):
        m.with_poses(m.poses[:4])
    bad = np.array(m.poses)
    bad[2, 7] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        m.with_poses(bad)
    with pytest.raises(ValueError, match="twist"):
        m.with_poses(m.poses, twist="sideways")  # type: ignore[arg-type]


def test_save_is_atomic_and_keeps_no_temp_files(tmp_path):
    m = procedural.walking(n_frames=5)
    target = tmp_path / "w.bvh"
    target.write_text("old content")
    m.save(target)
    assert target.read_text().startswith("HIERARCHY")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.bvh"]
    with pytest.raises(OSError):
        m.save(tmp_path / "missing_dir" / "w.bvh")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.bvh"]


@pytest.mark.parametrize(
    ("name", "frames"), [("35_01.bvh", None), ("35_01.amc", None), ("131_04.amc", 300)]
)
def test_cmu_round_trip(tmp_path, name, frames):
    m = load(cmu_path() / name)
    if frames:
        m = m[:frames]
    path = tmp_path / "rt.bvh"
    m.with_poses(m.poses).save(path)
    again = load(path)
    assert again.n_frames == m.n_frames
    assert _relative_error(again.poses, m.poses) < 1e-6
    assert np.allclose(again.root_positions, m.root_positions, atol=1e-6)


# ---------------------------------------------------------------------- rotation helpers
angles = st.floats(-3.1, 3.1)


@given(a=st.tuples(angles, st.floats(-1.5, 1.5), angles), order=st.sampled_from(ORDERS))
def test_euler_round_trip(a, order):
    R = euler_to_matrix(np.array(a), order)
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1)
    assert np.allclose(euler_to_matrix(matrix_to_euler(R, order), order), R, atol=1e-9)


@given(a=st.tuples(angles, angles), order=st.sampled_from(ORDERS), sign=st.sampled_from([-1, 1]))
def test_euler_gimbal_lock(a, order, sign):
    R = euler_to_matrix(np.array([a[0], sign * np.pi / 2, a[1]]), order)
    assert np.allclose(euler_to_matrix(matrix_to_euler(R, order), order), R, atol=1e-9)


vec = st.tuples(st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5)).map(np.array)


@given(a=vec, b=vec)
def test_swing_rotation_maps_direction(a, b):
    if np.linalg.norm(a) < 1e-3 or np.linalg.norm(b) < 1e-3:
        return
    R = swing_rotation(a, b)
    assert np.isclose(np.linalg.det(R), 1) and np.allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert np.allclose(R @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-7)
    assert np.allclose(swing_rotation(a, -a) @ a, -a, atol=1e-7)


@given(a=st.tuples(angles, angles, angles), seed=st.integers(0, 1000))
def test_best_rotation_recovers_rotation(a, seed):
    Q = euler_to_matrix(np.array(a), "ZYX")
    src = np.random.default_rng(seed).normal(size=(4, 3))
    assert np.allclose(best_rotation(src, src @ Q.T), Q, atol=1e-8)
