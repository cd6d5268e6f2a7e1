"""Any rig: joint sides from names, a static root handing its role down, reference frames."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gkpca.mocap import Motion, joint_side, load, procedural
from gkpca.mocap.bvh import parse_bvh
from gkpca.mocap.rig import body_root, is_reference_frame, known_unit_mm

# ------------------------------------------------------------------------------- joint_side
PARTS = ["Arm", "UpLeg", "Hand", "Shoulder", "Foot", "Knee", "Thumb", "Toe", "Hip"]


def _styles(side: str, part: str) -> list[str]:
    """Names of one body part on one side in the naming styles of common rigs."""
    word, letter = ("Left", "L") if side == "left" else ("Right", "R")
    low = letter.lower()
    return [
        f"{word}{part}",  # MotionBuilder / cgspeed
        f"{letter}{part}",  # cgspeed LThumb, LHipJoint
        f"{part}_{letter}",  # Bandai-Namco UpperLeg_L
        f"{part}.{letter}",  # Blender hand.L
        f"{letter}_{part}",  # L_Hand
        f"{part}{word}",  # Kinect HandLeft
        f"{word.lower()}_{part.lower()}",  # SMPL left_knee
        f"Bip01 {letter} {part}",  # 3ds Max Biped
        f"mixamorig:{word}{part}",  # Mixamo
        f"{low}{part}",  # Poser lShldr style
        f"{low}{part.lower()}",  # Acclaim lfemur style
        f"{part}_{letter}_End",  # an end site of a suffixed joint
    ]


@given(st.sampled_from(["left", "right"]), st.sampled_from(PARTS), st.data())
def test_joint_side_reads_prefixes_and_suffixes(side, part, data):
    name = data.draw(st.sampled_from(_styles(side, part)))
    assert joint_side(name) == side, name


@pytest.mark.parametrize(
    "name",
    ["Hips", "Spine1", "LowerBack", "lowerback", "lowerneck", "Neck1", "joint_Root", "root",
     "Head_End", "Chest", "thorax", "Reference", "Lip", "rib"],
)  # fmt: skip
def test_joint_side_centre_names(name):
    assert joint_side(name) == "centre"


def test_joint_side_of_real_acclaim_and_cgspeed_names():
    left = ["lhipjoint", "lfemur", "ltibia", "lfoot", "ltoes", "lclavicle", "lhumerus",
            "lradius", "lwrist", "lhand", "lfingers", "lthumb", "LHipJoint", "LeftToeBase",
            "LeftFingerBase", "LeftHandIndex1", "LThumb", "Toes_L", "Shoulder_L"]  # fmt: skip
    assert {joint_side(n) for n in left} == {"left"}
    right = [n.replace("Left", "Right").replace("_L", "_R") for n in left]
    right = ["r" + n[1:] if n[0] == "l" else ("R" + n[1:] if n[0] == "L" else n) for n in right]
    assert {joint_side(n) for n in right} == {"right"}


# ------------------------------------------------------------------------------- static root
STATIC_ROOT_BVH = """HIERARCHY
ROOT dummy
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT pelvis
  {
    OFFSET 0 90 0
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    JOINT leg_L
    {
      OFFSET 10 0 0
      CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 -80 0
      }
    }
    JOINT leg_R
    {
      OFFSET -10 0 0
      CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 -80 0
      }
    }
    JOINT chest
    {
      OFFSET 0 30 0
      CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
      End Site
      {
        OFFSET 0 20 0
      }
    }
  }
}
MOTION
"""


def static_root_text(n_frames: int, seed: int, root: tuple[float, ...] = (0,) * 6) -> str:
    """A Bandai-style take: six channels everywhere, a constant root, the pelvis walks 10 m."""
    rng = np.random.default_rng(seed)
    rows = []
    for f in range(n_frames):
        walk = [3 * np.sin(f / 5), 90 + rng.normal(0, 1), 1000.0 * f / max(n_frames - 1, 1)]
        pelvis = walk + list(rng.uniform(-180, 180, 3))
        legs = []
        for off in ([10, 0, 0], [-10, 0, 0], [0, 30, 0]):
            legs += list(np.add(off, rng.normal(0, 1e-3, 3))) + list(rng.uniform(-60, 60, 3))
        rows.append(" ".join(f"{v:.6f}" for v in list(root) + pelvis + legs))
    return STATIC_ROOT_BVH + f"Frames: {n_frames}\nFrame Time: 0.0333333\n" + "\n".join(rows)


def test_static_root_hands_the_root_role_to_its_child():
    m = parse_bvh(static_root_text(40, 0), "take.bvh")
    assert m.root_node == 1 and m.root_name == "pelvis"
    assert m.pose_columns[0] == "leg_L.x" and m.n_pose_features == 3 * 6
    # the pelvis walks 10 m; the pose columns only span the skeleton's size
    spread = np.ptp(m.poses, axis=0)
    lengths = np.linalg.norm(m.skeleton.offsets[m.pose_nodes], axis=1)
    assert np.all(spread <= 2 * np.repeat(lengths, 3) + 1e-2)
    assert np.ptp(m.positions[:, 1, 2]) > 900  # the trajectory is there, in the world
    # restored on output: poses -> motion reproduces the world positions
    back = m.with_poses(m.poses)
    assert np.allclose(back.positions, m.positions, atol=1e-9)


def test_body_root_motion_does_not_change_the_poses():
    """Moving and turning the body root (the pelvis) in every frame leaves the poses alone."""
    m = parse_bvh(static_root_text(30, 1), "take.bvh")
    rng = np.random.default_rng(5)
    Q, _ = np.linalg.qr(rng.normal(size=(30, 3, 3)))
    Q *= np.sign(np.linalg.det(Q))[:, None, None]
    rot = np.array(m.rotations)
    tr = np.array(m.translations)
    rot[:, 1] = Q @ rot[:, 1]
    tr[:, 1] = np.einsum("fij,fj->fi", Q, tr[:, 1]) + rng.normal(0, 500, (30, 3))
    moved = Motion(m.skeleton, rot, m.root_positions, m.frame_time, tr)
    assert moved.root_node == 1
    assert np.allclose(moved.poses, m.poses, atol=1e-9)
    assert not np.allclose(moved.positions, m.positions)


def test_a_moving_or_branching_root_keeps_the_role():
    moving = parse_bvh(static_root_text(20, 2).replace("\n0.000000 ", "\n0.5 ", 1), "t.bvh")
    assert moving.root_node == 0  # one root value differs in one frame: a real root
    assert moving.n_pose_features == 3 * 7
    walk = procedural.walking(n_frames=10)
    assert walk.root_node == 0 and walk.n_pose_features == 111  # Hips has three children
    # a constant root that is not at rest (a Z-up to Y-up turn) also hands the role down
    turned = parse_bvh(static_root_text(20, 3, root=(0, 0, 0, 0, -90, 0)), "t.bvh")
    assert turned.root_node == 1
    one = parse_bvh(static_root_text(1, 3), "t.bvh")
    assert one.root_node == 0  # one frame cannot tell a dummy from a still root
    long = parse_bvh(static_root_text(9, 3), "t.bvh")
    assert long[:1].root_node == 1  # a slice keeps the take's body root


def test_body_root_walks_down_a_chain_of_dummies():
    parents = np.array([-1, 0, 1, 2, 2])
    ends = np.array([False, False, False, True, True])
    R = np.broadcast_to(np.eye(3), (4, 5, 3, 3)).copy()
    t = np.zeros((4, 5, 3))
    t[:, 2, 0] = np.arange(4.0)
    assert body_root(parents, ends, R, t) == 2
    t[1, 1, 1] = 1.0
    assert body_root(parents, ends, R, t) == 1


def test_root_node_must_be_on_the_chain():
    walk = procedural.walking(n_frames=3)
    with pytest.raises(ValueError, match="root_node"):
        Motion(walk.skeleton, walk.rotations, walk.root_positions, 0.01, root_node=1)


def test_known_units():
    assert known_unit_mm(procedural.walking(n_frames=2).skeleton.names) == pytest.approx(
        56.444, 1e-4
    )
    assert parse_bvh(static_root_text(3, 0), "t.bvh").unit_mm is None


# ------------------------------------------------------------------------------ reference frame
def _insert_first_frame(text: str, row: list[str]) -> str:
    lines = text.splitlines()
    at = next(i for i, ln in enumerate(lines) if ln.startswith("Frames:"))
    n = int(lines[at].split()[1])
    lines[at] = f"Frames: {n + 1}"
    lines.insert(at + 2, " ".join(row))
    return "\n".join(lines) + "\n"


def _cgspeed_reference(first: list[str]) -> list[str]:
    """cgspeed's made-up frame: the next frame's root position, whole-degree rest pose."""
    ref = first[:3] + ["0"] * (len(first) - 3)
    for k, v in ((9, "-21"), (24, "21"), (47, "-16"), (50, "21"), (53, "11"), (57, "-8")):
        if k < len(ref):
            ref[k] = v
    return ref


def test_reference_frame_found_although_the_first_frames_glitch(tmp_path):
    walk = procedural.walking(n_frames=80, seed=2)
    p = tmp_path / "w.bvh"
    walk.save(p)
    text = p.read_text()
    lines = text.splitlines()
    at = next(i for i, ln in enumerate(lines) if ln.startswith("Frame Time"))
    # the capture's own first frames glitch: 40 degrees on every joint for 3 frames
    for f in (1, 2, 3):
        row = lines[at + f].split()
        row[3:] = [f"{float(v) + 40.0 * (-1) ** k:.6f}" for k, v in enumerate(row[3:])]
        lines[at + f] = " ".join(row)
    glitchy = "\n".join(lines) + "\n"
    first = lines[at + 1].split()
    with_ref = _insert_first_frame(glitchy, _cgspeed_reference(first))
    m = parse_bvh(with_ref, "g.bvh")
    assert m.reference_frame is not None and m.n_frames == 80
    assert np.allclose(m.poses, parse_bvh(glitchy, "g.bvh").poses)
    # the glitchy clip alone has no reference frame
    assert parse_bvh(glitchy, "g.bvh").reference_frame is None


def test_reference_frame_needs_what_makes_it_synthetic():
    rot = np.array([[0.0, 0, -21, 0, 8], [1.5, -2.25, -20.1, 3.7, 8.2], [1.6, -2.2, -20, 3.9, 8.1]])
    pos = np.array([[4.4, 17.9, -21.1], [4.4, 17.9, -21.1], [4.41, 17.88, -20.9]])
    root = rot[:, :2]
    assert is_reference_frame(rot, pos, root, 20.0)
    assert not is_reference_frame(rot + 0.5, pos, root + 0.5, 20.0)  # fractional angles
    assert not is_reference_frame(np.round(rot), pos, np.round(root), 20.0)  # all whole
    moved = pos.copy()
    moved[0] += 0.3
    assert not is_reference_frame(rot, moved, root, 20.0)  # not at the next root position
    turned = rot.copy()
    turned[0, 0] = 90.0
    assert not is_reference_frame(turned, pos, turned[:, :2], 20.0)  # the root turned
    busy = rot.copy()
    busy[0] = [10.0, 20, -21, 30, 8]
    assert not is_reference_frame(busy, pos, np.zeros((3, 2)), 20.0)  # not the rest pose
    assert not is_reference_frame(rot[:1], pos[:1], root[:1], 20.0)  # one frame


def test_whole_degree_files_keep_their_first_frame(tmp_path):
    walk = procedural.walking(n_frames=30, seed=3)
    p = tmp_path / "w.bvh"
    walk.save(p)
    lines = p.read_text().splitlines()
    at = lines.index("MOTION") + 3
    first = lines[at].split()
    whole = [" ".join(str(round(float(v))) for v in ln.split()) for ln in lines[at:]]
    rounded = "\n".join(lines[:at] + whole) + "\n"
    ref = _cgspeed_reference([str(round(float(v))) for v in first])
    assert not parse_bvh(_insert_first_frame(rounded, ref), "d.bvh").reference_frame_dropped
    text = "\n".join(lines) + "\n"
    assert parse_bvh(_insert_first_frame(text, _cgspeed_reference(first)), "e.bvh").reference_frame


def test_reference_frame_passes_through_unchanged(tmp_path):
    walk = procedural.walking(n_frames=25, seed=4)
    p = tmp_path / "w.bvh"
    walk.save(p)
    text = p.read_text()
    first = text.splitlines()[text.splitlines().index("MOTION") + 3].split()
    q = tmp_path / "ref.bvh"
    q.write_text(_insert_first_frame(text, _cgspeed_reference(first)))
    m = load(q)
    raw = load(q, drop_reference_frame=False)
    assert m.reference_frame is not None and "reference" in m.reference_frame_summary()
    noisy = m.with_poses(m.poses + np.random.default_rng(0).normal(0, 0.3, m.poses.shape))
    out = noisy.with_reference_frame()
    assert out.n_frames == raw.n_frames and not out.reference_frame_dropped
    assert np.allclose(out.rotations[0], raw.rotations[0]) and np.allclose(
        out.poses[0], raw.poses[0]
    )
    assert np.allclose(out.poses[1:], noisy.poses)
    r = tmp_path / "out.bvh"
    out.save(r)
    again = load(r)
    assert again.n_frames == m.n_frames and again.reference_frame is not None
    assert np.allclose(again.reference_frame.poses, m.reference_frame.poses, atol=1e-6)
    assert m[3:9].with_poses(m[3:9].poses).reference_frame is m.reference_frame
    assert walk.with_reference_frame() is walk


def test_pictures_of_a_static_root_rig_follow_the_body_and_colour_its_sides():
    pytest.importorskip("matplotlib")
    from gkpca import viz

    m = parse_bvh(static_root_text(30, 6), "take.bvh")
    pairs, colours = viz._segments(m)
    assert all(a >= m.root_node for a, _ in pairs)  # nothing drawn from the dummy root
    assert {"tab:blue", "tab:red"} <= set(colours)
    v = viz.project(m, azimuth=0.0)
    # the camera follows the pelvis, not the dummy: the figure stays within its own size
    assert np.ptp(v[..., 0]) < 3 * 80
    assert np.allclose(v[:, 0], v[:, 1])  # the dummy is drawn at the body root
