"""Every motion file in $GKPCA_DATA (CMU BVH, CMU AMC with its ASF, Bandai-Namco BVH).

Each file: loads; finite poses; no world trajectory or root orientation in the pose (every
pose column spans at most its bone's length twice, and moving the body root leaves the poses
alone); ``with_poses(poses)`` reproduces the positions; save -> load keeps the frame count and
the reference frame; left and right joints found in pairs; the length unit is known.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from conftest import data_root, require_data
from gkpca.mocap import Motion, joint_side, load


def _files() -> list[Path]:
    root = data_root()
    cmu, bandai = root / "cmu", root / "bandai"
    return sorted(cmu.glob("*.bvh")) + sorted(cmu.glob("*.amc")) + sorted(bandai.glob("*.bvh"))


FILES = _files()


@pytest.fixture(scope="module", params=FILES or [None], ids=lambda p: p.name if p else "none")
def path(request) -> Path:
    if request.param is None:
        msg = f"no motion files under {data_root()} (set GKPCA_DATA)"
        if require_data():
            pytest.fail(msg + " and GKPCA_REQUIRE_DATA=1")
        pytest.skip(msg)
    return request.param


@pytest.fixture(scope="module")
def motion(path) -> Motion:
    return load(path)


def test_every_data_folder_is_present():
    if require_data():
        names = {p.parent.name for p in FILES}
        assert names == {"cmu", "bandai"}, f"found {sorted(names)} under {data_root()}"
        assert sum(p.suffix == ".amc" for p in FILES) >= 1
    elif not FILES:
        pytest.skip("no data")


def test_loads_with_finite_poses(motion, path):
    assert motion.n_frames > 10
    assert motion.poses.shape == (motion.n_frames, motion.n_pose_features)
    assert np.all(np.isfinite(motion.poses)) and np.all(np.isfinite(motion.positions))
    expect_root = "Hips" if path.parent.name == "bandai" else motion.skeleton.names[0]
    assert motion.root_name == expect_root


def test_no_trajectory_in_the_pose(motion):
    spread = np.ptp(motion.poses, axis=0)
    rest = np.linalg.norm(motion.skeleton.offsets[motion.pose_nodes], axis=1)
    # Bandai's position channels below the hips stay near the OFFSET: allow 1 % of the bone
    bound = 2 * 1.01 * np.repeat(rest, 3) + 1e-6
    worst = int(np.argmax(spread - bound))
    assert np.all(spread <= bound), (motion.pose_columns[worst], spread[worst], bound[worst])
    # the trajectory itself is large: the walks and the hop travel
    travel = np.ptp(motion.positions[:, motion.root_node], axis=0).max()
    assert travel > 0


def test_moving_the_body_root_leaves_the_poses(motion):
    b = motion.root_node
    F = motion.n_frames
    rng = np.random.default_rng(0)
    Q, _ = np.linalg.qr(rng.normal(size=(F, 3, 3)))
    Q *= np.sign(np.linalg.det(Q))[:, None, None]
    rot = np.array(motion.rotations)
    rot[:, b] = Q @ rot[:, b]
    root, tr = np.array(motion.root_positions), motion.translations
    if b == 0:
        root += rng.normal(0, 100, root.shape)
    else:
        tr = np.array(motion.local_translations)
        tr[:, b] = np.einsum("fij,fj->fi", Q, tr[:, b]) + rng.normal(0, 100, (F, 3))
    moved = Motion(motion.skeleton, rot, root, motion.frame_time, tr, root_node=b)
    assert np.allclose(moved.poses, motion.poses, atol=1e-9)


def test_with_poses_reproduces_the_positions(motion):
    back = motion.with_poses(motion.poses)
    scale = np.abs(motion.positions).max()
    assert np.allclose(back.positions, motion.positions, atol=1e-9 * scale)
    assert np.allclose(back.poses, motion.poses, atol=1e-9 * scale)


def test_save_and_load_keep_frames_and_the_reference_frame(motion, path, tmp_path_factory):
    out = tmp_path_factory.mktemp("saved") / (path.stem + ".bvh")
    full = motion.with_reference_frame()
    full.save(out)
    again = load(out)
    assert again.n_frames == motion.n_frames
    cgspeed = path.suffix == ".bvh" and path.parent.name == "cmu"
    assert (motion.reference_frame is not None) == cgspeed  # only cgspeed has a made-up frame
    assert (again.reference_frame is None) == (motion.reference_frame is None)
    if cgspeed:
        raw = load(path, drop_reference_frame=False)
        assert full.n_frames == raw.n_frames
        assert np.allclose(again.reference_frame.positions, raw.positions[:1], atol=1e-6)
    assert again.root_node == motion.root_node
    scale = np.abs(motion.poses).max()
    assert np.allclose(again.poses, motion.poses, atol=1e-6 * scale)


_SWAP = [("Left", "Right"), ("_L", "_R"), ("L", "R"), ("l", "r")]


def _mirror(name: str, names: set[str]) -> str | None:
    """The opposite side's name: the first side marker swapped that gives an existing name."""
    for a, b in _SWAP:
        for m in re.finditer(re.escape(a), name):
            cand = name[: m.start()] + b + name[m.end() :]
            if cand in names:
                return cand
    return None


def test_left_and_right_sides_come_in_pairs(motion):
    names = motion.skeleton.names
    sides = {n: joint_side(n) for n in names}
    left = [n for n in names if sides[n] == "left"]
    right = [n for n in names if sides[n] == "right"]
    assert len(left) == len(right) >= 8
    have = set(names)
    for n in left:
        m = _mirror(n, have)
        assert m is not None and sides[m] == "right", n
    # the sides are the body's: where each side's limbs leave the centre (the first side
    # joints under a centre joint, followed down until left and right part), left minus right
    # points the same way for every pair
    sk = motion.skeleton
    P = motion.pose_positions().mean(axis=0)
    block = {int(n): k for k, n in enumerate(motion.pose_nodes)}

    def parting(a: int, b: int) -> np.ndarray | None:
        while np.linalg.norm(P[block[a]] - P[block[b]]) < 1e-9:
            ka, kb = sk.children(a), sk.children(b)
            if len(ka) != 1 or len(kb) != 1:
                return None
            a, b = ka[0], kb[0]
        return P[block[a]] - P[block[b]]

    firsts = [n for n in left if sides[sk.names[sk.parents[sk.index(n)]]] == "centre"]
    d = [parting(sk.index(n), sk.index(_mirror(n, have))) for n in firsts]
    assert len(d) >= 2 and all(v is not None for v in d), firsts
    assert all(float(a @ b) > 0 for a in d for b in d)


def test_length_unit_is_known(motion, path):
    expect = 10.0 if path.parent.name == "bandai" else 25.4 / 0.45
    assert motion.unit_mm == pytest.approx(expect)
