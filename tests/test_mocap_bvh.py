"""BVH reader: semantics against hand-computed geometry, bad input, real cgspeed files."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gkpca.mocap import MocapFormatError, ParseError, load, procedural
from gkpca.mocap.bvh import parse_bvh
from mocap_helpers import TINY_BVH, TINY_CHANNELS, cmu_path, tiny_bvh_text


def _rot(axis: str, deg: float) -> np.ndarray:
    """Independent oracle: an elementary rotation written out by hand."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return {
        "X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def _frame(values: list[float]) -> str:
    return TINY_BVH.replace("Frames: 3", "Frames: 1") + " ".join(map(str, values)) + "\n"


def _zero_frame() -> list[float]:
    v = [0.0] * TINY_CHANNELS
    v[13:16] = [2, 1, 0]  # arm position channels equal to its offset
    return v


@pytest.fixture
def cmu():
    return cmu_path()


def test_rest_pose_poses_are_the_offsets():
    m = parse_bvh(_frame(_zero_frame()), "rest.bvh")
    offsets = m.skeleton.offsets[1:]
    assert np.allclose(m.poses.reshape(-1, 3), offsets)
    assert m.pose_columns[:3] == ["thigh.x", "thigh.y", "thigh.z"]
    assert "shin_End.x" in m.pose_columns
    assert m.skeleton.n_end_sites == 3


def test_root_orientation_and_translation_are_ignored_in_poses():
    a = _zero_frame()
    b = list(a)
    b[0:6] = [5, -3, 7, 40, -25, 60]
    ma, mb = parse_bvh(_frame(a)), parse_bvh(_frame(b))
    assert np.allclose(ma.poses, mb.poses)
    # but the world positions do move with the root
    assert not np.allclose(ma.positions, mb.positions)
    assert np.allclose(mb.root_positions[0], [5, -3, 7])


def test_channel_order_is_applied_as_listed():
    # thigh has "Xrotation Yrotation Zrotation": R = Rx @ Ry @ Rz
    v = _zero_frame()
    v[6:9] = [30, 50, -70]
    m = parse_bvh(_frame(v))
    R = _rot("X", 30) @ _rot("Y", 50) @ _rot("Z", -70)
    shin = m.poses.reshape(-1, 3)[m.skeleton.index("shin") - 1]
    assert np.allclose(shin, R @ [0, -4, 0])
    # the same angles in another order give another answer (the order matters)
    assert not np.allclose(shin, _rot("Z", -70) @ _rot("Y", 50) @ _rot("X", 30) @ [0, -4, 0])


def test_rotations_compose_down_the_chain():
    v = _zero_frame()
    v[6:9] = [90, 0, 0]  # thigh: Rx(90)
    v[9] = -45  # shin: Rx(-45)
    m = parse_bvh(_frame(v))
    rel = m.poses.reshape(-1, 3)
    end = rel[m.skeleton.index("shin_End") - 1]
    assert np.allclose(end, _rot("X", 90) @ _rot("X", -45) @ [0, -4, 1])
    # world position of the shin end: root offset is replaced by the root position channels
    pos = m.positions[0]
    expect = np.array([0, 0, 0]) + [1, 0, 0] + _rot("X", 90) @ [0, -4, 0] + end
    assert np.allclose(pos[m.skeleton.index("shin_End")], expect)


def test_non_root_position_channels_replace_the_offset():
    v = _zero_frame()
    v[13:16] = [2.5, 1.5, -0.5]
    m = parse_bvh(_frame(v))
    assert m.translations is not None
    arm = m.poses.reshape(-1, 3)[m.skeleton.index("arm") - 1]
    assert np.allclose(arm, [2.5, 1.5, -0.5])


@pytest.mark.parametrize("newline", ["\r\n", "\r"])
def test_line_endings_do_not_matter(newline):
    lf = parse_bvh(tiny_bvh_text(4, seed=2))
    other = parse_bvh(tiny_bvh_text(4, seed=2, newline=newline))
    assert np.array_equal(lf.poses, other.poses)
    assert lf.frame_time == other.frame_time == pytest.approx(0.04)


def test_glued_braces_and_tabs_are_tolerated():
    text = tiny_bvh_text(2).replace("{\n", "{").replace("  ", "\t")
    assert parse_bvh(text).n_frames == 2


@pytest.mark.parametrize(
    ("edit", "line", "fragment"),
    [
        (lambda t: t.rsplit("\n", 2)[0] + "\n", None, "truncated"),
        (
            lambda t: t.replace("CHANNELS 1 Xrotation", "CHANNELS 2 Xrotation"),
            "CHANNELS 2",
            "unknown channel",
        ),
        (lambda t: t.replace("Frames: 3", "Frames: 0"), "Frames:", "empty motion"),
        (lambda t: t.replace("Frame Time: 0.04", "Frame Time: -1"), "Frame Time", "positive"),
        (lambda t: t.replace("OFFSET 0 -4 0", "OFFSET 0 -4"), "OFFSET 0 -4", "number"),
        (lambda t: t.replace("MOTION", "MOTON"), None, "MOTON"),
        (lambda t: t.replace("HIERARCHY", "HIERARCHIE"), "HIERARCHIE", "HIERARCHY"),
        (
            lambda t: t.replace("Zrotation Xrotation Yrotation", "Zrotation Wrotation Yrotation"),
            "Wrotation",
            "Wrotation",
        ),
        (
            lambda t: t.replace("JOINT head", "JOINT arm"),
            "JOINT arm\n    {\n      OFFSET 0 2",
            "duplicate",
        ),
        (lambda t: t.replace("MOTION", "}\nMOTION", 1), "}\nMOTION", "unexpected"),
    ],
)
def test_bad_input_names_file_and_line(edit, line, fragment):
    text = edit(tiny_bvh_text(3))
    with pytest.raises(MocapFormatError) as info:
        parse_bvh(text, "bad.bvh")
    msg = str(info.value)
    assert msg.startswith("bad.bvh")
    assert fragment in msg
    if line is not None:
        expected = text[: text.index(line)].count("\n") + 1
        assert info.value.line == expected and f"bad.bvh:{expected}:" in msg


@pytest.mark.parametrize("junk", ["nan", "inf", "1.0.0", "x"])
def test_bad_values_in_frames(junk):
    lines = tiny_bvh_text(3).splitlines()
    lines[-2] = lines[-2].replace(lines[-2].split()[5], junk, 1)
    with pytest.raises(ParseError) as info:
        parse_bvh("\n".join(lines) + "\n", "v.bvh")
    assert info.value.line == len(lines) - 1


def test_wrong_value_count_in_a_frame():
    lines = tiny_bvh_text(3).splitlines()
    lines[-1] += " 1.0"
    with pytest.raises(
        MocapFormatError,
        match=f"{TINY_CHANNELS + 1} values, the hierarchy declares {TINY_CHANNELS}",
    ):
        parse_bvh("\n".join(lines), "w.bvh")


def test_extra_frames_are_an_error():
    with pytest.raises(MocapFormatError, match="more frame lines"):
        parse_bvh(tiny_bvh_text(3).replace("Frames: 3", "Frames: 2"))


def test_missing_file_and_binary_file(tmp_path):
    with pytest.raises(MocapFormatError, match="not found"):
        load(tmp_path / "nope.bvh")
    p = tmp_path / "bin.bvh"
    p.write_bytes(b"HIERARCHY\x00\x01")
    with pytest.raises(MocapFormatError, match="binary"):
        load(p)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_mutated_files_raise_only_parse_errors(data):
    text = tiny_bvh_text(3, seed=1)
    kind = data.draw(
        st.sampled_from(["delete_line", "replace_token", "truncate", "duplicate_line"])
    )
    lines = text.splitlines()
    if kind == "truncate":
        cut = data.draw(st.integers(0, len(text) - 1))
        text = text[:cut]
    elif kind == "delete_line":
        k = data.draw(st.integers(0, len(lines) - 1))
        text = "\n".join(lines[:k] + lines[k + 1 :])
    elif kind == "duplicate_line":
        k = data.draw(st.integers(0, len(lines) - 1))
        text = "\n".join(lines[: k + 1] + lines[k:])
    else:
        tokens = text.split(" ")
        k = data.draw(st.integers(0, len(tokens) - 1))
        tokens[k] = data.draw(
            st.sampled_from(["", "{", "}", "nan", "-", "End", "JOINT", "1e999", "ROOT", "7"])
        )
        text = " ".join(tokens)
    try:
        m = parse_bvh(text, "mut.bvh")
    except MocapFormatError as exc:
        assert str(exc).startswith("mut.bvh")
    else:
        assert np.all(np.isfinite(m.poses)) and m.n_frames >= 1


def test_reference_frame_auto_detection_on_synthetic_motion(tmp_path):
    walk = procedural.walking(n_frames=40, seed=4)
    p = tmp_path / "walk.bvh"
    walk.save(p)
    assert not load(p).reference_frame_dropped  # captured-looking first frame is kept
    # prepend a made-up integer pose (cgspeed style) -> auto drops it, False keeps it
    lines = p.read_text().splitlines()
    at = lines.index("MOTION")
    first = lines[at + 3].split()
    fake = first[:3] + ["0"] * (len(first) - 3)
    lines[at + 1] = "Frames: 41"
    lines.insert(at + 3, " ".join(fake))
    q = tmp_path / "with_ref.bvh"
    q.write_text("\n".join(lines) + "\n")
    auto, keep, drop = (
        load(q),
        load(q, drop_reference_frame=False),
        load(q, drop_reference_frame=True),
    )
    assert auto.reference_frame_dropped and auto.n_frames == 40
    assert keep.n_frames == 41 and not keep.reference_frame_dropped
    assert np.allclose(auto.poses, drop.poses)
    assert np.allclose(auto.poses, walk.poses, atol=1e-6)


# ---------------------------------------------------------------------- real cgspeed files
def _naive_fk(text: str, frame: int) -> dict[str, np.ndarray]:
    """Independent oracle: recursive FK straight from the text, no numpy vectorisation."""
    tokens = text.split()
    k = 0
    stack: list[tuple[str, np.ndarray, list[str]]] = []
    nodes: list[tuple[str, int, np.ndarray, list[str]]] = []
    parent_of: list[int] = []
    while tokens[k] != "MOTION":
        t = tokens[k]
        if t in ("ROOT", "JOINT"):
            stack.append((tokens[k + 1], np.zeros(3), []))
            k += 2
        elif t == "End":
            stack.append((f"{nodes[-1][0]}_End" if nodes else "end", np.zeros(3), []))
            k += 2
        elif t == "OFFSET":
            stack[-1][1][:] = [float(x) for x in tokens[k + 1 : k + 4]]
            k += 4
        elif t == "CHANNELS":
            n = int(tokens[k + 1])
            stack[-1][2].extend(tokens[k + 2 : k + 2 + n])
            k += 2 + n
        elif t == "{":
            name, off, ch = stack[-1]
            parent_of.append(len(nodes) - 1 if not nodes else _open_parent(nodes, stack))
            nodes.append((name, len(stack) - 1, off, ch))
            k += 1
        else:
            if t == "}":
                stack.pop()
            k += 1
    values = [float(x) for x in text.split("Frame Time:")[1].splitlines()[1 + frame].split()]
    pos: dict[str, np.ndarray] = {}
    rot: dict[int, np.ndarray] = {}
    world_pos: dict[int, np.ndarray] = {}
    col = 0
    for i, (name, _depth, off, ch) in enumerate(nodes):
        R = np.eye(3)
        t = off.copy()
        for c in ch:
            if c.endswith("rotation"):
                R = R @ _rot(c[0], values[col])
            else:
                t["XYZ".index(c[0])] = values[col]
            col += 1
        p = parent_of[i]
        if p < 0:
            rot[i], world_pos[i] = R, t
        else:
            world_pos[i] = world_pos[p] + rot[p] @ t
            rot[i] = rot[p] @ R
        pos[name] = world_pos[i]
    return pos


def _open_parent(nodes, stack):
    depth = len(stack) - 2
    for j in range(len(nodes) - 1, -1, -1):
        if nodes[j][1] == depth:
            return j
    return -1


def test_cgspeed_walk_against_naive_fk(cmu):
    path = cmu / "35_01.bvh"
    text = path.read_text()
    m = load(path, drop_reference_frame=False)
    for frame in (0, 150, 358):
        oracle = _naive_fk(text, frame)
        for name, p in oracle.items():
            if name.endswith("_End") and name not in m.skeleton.names:
                continue
            assert np.allclose(m.positions[frame, m.skeleton.index(name)], p, atol=1e-9), name


@pytest.mark.parametrize("name", ["35_01.bvh", "35_02.bvh", "07_01.bvh"])
def test_cgspeed_files(cmu, name):
    m = load(cmu / name)
    assert m.reference_frame_dropped
    raw = load(cmu / name, drop_reference_frame=False)
    assert raw.n_frames == m.n_frames + 1
    assert np.allclose(raw.poses[1:], m.poses)
    assert m.skeleton.n_joints == 31 and m.skeleton.n_end_sites == 7
    assert m.poses.shape == (m.n_frames, 3 * 37)
    lengths = np.linalg.norm(m.poses.reshape(m.n_frames, -1, 3), axis=2)
    assert np.allclose(lengths, lengths[0], atol=1e-9)  # bone lengths constant over frames
    assert np.allclose(lengths[0], m.skeleton.bone_lengths[1:])
    assert m.frame_time == pytest.approx(1 / 120, rel=1e-3)
