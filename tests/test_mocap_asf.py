"""ASF/AMC reader: Acclaim conventions against hand geometry, bad input, CMU files."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gkpca.mocap import MocapFormatError, load
from gkpca.mocap.asf import parse_amc, parse_asf
from mocap_helpers import TINY_ASF, cmu_path, pairwise_distances, tiny_amc_text


def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return {
        "X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def _amc(root="0 0 0 0 0 0", spine="0 0 0", upperarm="0", forearm="0 0", header=":DEGREES") -> str:
    return f"{header}\n1\nroot {root}\nspine {spine}\nupperarm {upperarm}\nforearm {forearm}\n"


@pytest.fixture
def tiny():
    return parse_asf(TINY_ASF, "tiny.asf")


@pytest.fixture
def cmu():
    return cmu_path()


def _rel(m, name):
    return m.poses.reshape(m.n_frames, -1, 3)[:, m.skeleton.index(name) - 1]


def test_skeleton_layout(tiny):
    sk = tiny.skeleton
    assert sk.names == ("root", "spine", "upperarm", "forearm", "forearm_end", "neck", "neck_end")
    # a bone's node sits at its proximal end: its offset is the parent bone's vector
    assert np.allclose(sk.offsets[sk.index("upperarm")], [0, 3, 0])
    assert np.allclose(sk.offsets[sk.index("forearm")], [2, 0, 0])
    assert np.allclose(sk.offsets[sk.index("forearm_end")], [1.5, 0, 0])
    assert np.allclose(sk.offsets[sk.index("spine")], [0, 0, 0])


def test_rest_pose(tiny):
    m = parse_amc(_amc(), tiny)
    assert np.allclose(m.poses.reshape(-1, 3), tiny.skeleton.offsets[1:])


def test_bone_axis_defines_the_rotation_frame(tiny):
    # upperarm: axis 0 0 90 XYZ, dof rx -> a rotation about C x = the global Y axis
    m = parse_amc(_amc(upperarm="30"), tiny)
    assert np.allclose(_rel(m, "forearm")[0], _rot("Y", 30) @ [2, 0, 0])


def test_dof_order_sets_value_order_and_rotation_order(tiny):
    # forearm: dof rz rx -> values (rz, rx), applied rz first: M = Rx(rx) @ Rz(rz)
    m = parse_amc(_amc(forearm="40 -25"), tiny)
    expect = _rot("X", -25) @ _rot("Z", 40) @ [1.5, 0, 0]
    assert np.allclose(_rel(m, "forearm_end")[0], expect)
    assert not np.allclose(_rel(m, "forearm_end")[0], _rot("Z", 40) @ _rot("X", -25) @ [1.5, 0, 0])


def test_root_order_and_translation(tiny):
    # root order TX TY TZ RZ RY RX: rotations applied Z, then Y, then X -> Rx Ry Rz
    m = parse_amc(_amc(root="1 2 3 90 90 0"), tiny)
    spine_end = m.positions[0, tiny.skeleton.index("upperarm")]
    assert np.allclose(m.root_positions[0], [1, 2, 3])
    assert np.allclose(spine_end, [1, 2, 3] + _rot("Y", 90) @ _rot("Z", 90) @ [0, 3, 0])
    # and the pose vectors ignore the root
    assert np.allclose(m.poses, parse_amc(_amc(), tiny).poses)


def test_parent_rotation_carries_children(tiny):
    m = parse_amc(_amc(spine="0 0 90", upperarm="30"), tiny)
    assert np.allclose(_rel(m, "upperarm")[0], _rot("Z", 90) @ [0, 3, 0])
    assert np.allclose(_rel(m, "forearm")[0], _rot("Z", 90) @ _rot("Y", 30) @ [2, 0, 0])


def test_radians(tiny):
    deg = parse_amc(_amc(upperarm="30", forearm="10 20"), tiny)
    rad = parse_amc(
        _amc(
            upperarm=str(np.radians(30)),
            forearm=f"{np.radians(10)} {np.radians(20)}",
            header=":RADIANS",
        ),
        tiny,
    )
    assert np.allclose(deg.poses, rad.poses)
    asf_rad = parse_asf(
        TINY_ASF.replace("angle deg", "angle rad").replace(
            "axis 0 0 90 XYZ", f"axis 0 0 {np.pi / 2} XYZ"
        )
    )
    by_unit = parse_amc(
        _amc(upperarm=str(np.radians(30)), forearm=f"{np.radians(10)} {np.radians(20)}", header=""),
        asf_rad,
    )
    assert np.allclose(deg.poses, by_unit.poses)


def test_crlf_and_comments(tiny):
    a = parse_amc(tiny_amc_text(3), tiny)
    b = parse_amc(tiny_amc_text(3).replace("\n", "\r\n"), parse_asf(TINY_ASF.replace("\n", "\r\n")))
    assert np.array_equal(a.poses, b.poses)
    assert a.frame_time == pytest.approx(1 / 120)


def test_bone_lengths_constant(tiny):
    m = parse_amc(tiny_amc_text(20, seed=3), tiny)
    lengths = np.linalg.norm(m.poses.reshape(20, -1, 3), axis=2)
    assert np.allclose(lengths, tiny.skeleton.bone_lengths[1:])


@pytest.mark.parametrize(
    ("text", "line", "fragment"),
    [
        (_amc() + "2\nroot 0 0 0 0 0 0\nspine 0 0 0\n", 9, "lacks bones: upperarm, forearm"),
        (_amc().replace("upperarm 0", "elbow 0"), 5, "unknown bone 'elbow'"),
        (_amc().replace("spine 0 0 0", "spine 0 0"), 4, "2 values, its dof lists 3"),
        (_amc().replace("spine 0 0 0", "spine 0 abc 0"), 4, "not a number"),
        (_amc().replace("spine 0 0 0", "spine 0 nan 0"), 4, "NaN"),
        (":DEGREES\n", 1, "empty motion"),
        (_amc() + "3\n", 7, "frame number 3 follows 1"),
        (_amc().replace("forearm 0 0", "spine 0 0 0"), 6, "appears twice"),
        ("root 0 0 0 0 0 0\n", 1, "expected a frame number"),
    ],
)
def test_bad_amc(tiny, text, line, fragment):
    with pytest.raises(MocapFormatError) as info:
        parse_amc(text, tiny, "bad.amc")
    assert fragment in str(info.value)
    assert str(info.value).startswith(f"bad.amc:{line}:")


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (lambda t: t.replace("    length 2\n", ""), "lacks direction or length"),
        (
            lambda t: t.replace("spine upperarm neck", "spine upperarm neck tail"),
            "unknown bone 'tail'",
        ),
        (lambda t: t.replace("    upperarm forearm\n", ""), "'forearm' is not in the hierarchy"),
        (lambda t: t.replace("dof rz rx", "dof rz rq"), "unknown dof"),
        (lambda t: t.replace("dof rz rx", "dof rz tx"), "not supported"),
        (
            lambda t: t.replace(
                "direction 1 0 0\n    length 1.5", "direction 1 x 0\n    length 1.5"
            ),
            "non-numeric",
        ),
        (lambda t: t.replace("axis 10 20 30 XYZ", "axis 10 20 30 XYQ"), "bad axis order"),
        (lambda t: t.split(":hierarchy")[0], "missing :hierarchy"),
        (lambda t: t.replace("  end\n:hierarchy", ":hierarchy"), "lacks 'end'"),
        (lambda t: t.replace(":bonedata", ":bonedatum"), "unknown ASF section"),
        (lambda t: t.replace("root spine", "root spine\n    neck spine"), "two parents"),
    ],
)
def test_bad_asf(edit, fragment):
    with pytest.raises(MocapFormatError) as info:
        parse_asf(edit(TINY_ASF), "bad.asf")
    assert fragment in str(info.value)
    assert str(info.value).startswith("bad.asf")


def test_missing_asf_is_a_parse_error(tmp_path):
    amc = tmp_path / "77_01.amc"
    amc.write_text(tiny_amc_text(2))
    with pytest.raises(MocapFormatError, match="77.asf not found"):
        load(amc)
    with pytest.raises(MocapFormatError, match="not found"):
        load(amc, skeleton=tmp_path / "other.asf")
    (tmp_path / "77.asf").write_text(TINY_ASF)
    assert load(amc).n_frames == 2  # found beside it by the CMU naming


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_mutated_amc_and_asf_raise_only_parse_errors(data):
    which = data.draw(st.sampled_from(["amc", "asf"]))
    text = tiny_amc_text(3, seed=5) if which == "amc" else TINY_ASF
    lines = text.splitlines()
    kind = data.draw(st.sampled_from(["delete", "junk", "truncate", "swap"]))
    if kind == "truncate":
        text = text[: data.draw(st.integers(0, len(text) - 1))]
    elif kind == "delete":
        k = data.draw(st.integers(0, len(lines) - 1))
        text = "\n".join(lines[:k] + lines[k + 1 :])
    elif kind == "swap":
        i, j = data.draw(st.integers(0, len(lines) - 1)), data.draw(st.integers(0, len(lines) - 1))
        lines[i], lines[j] = lines[j], lines[i]
        text = "\n".join(lines)
    else:
        words = text.split(" ")
        k = data.draw(st.integers(0, len(words) - 1))
        words[k] = data.draw(
            st.sampled_from(["", "nan", "inf", "begin", "end", ":root", "root", "x", "1e400", "5"])
        )
        text = " ".join(words)
    try:
        if which == "amc":
            m = parse_amc(text, parse_asf(TINY_ASF), "mut.amc")
        else:
            m = parse_amc(tiny_amc_text(2), parse_asf(text, "mut.asf"), "ok.amc")
    except MocapFormatError as exc:
        assert str(exc).startswith(("mut.", "ok.amc"))
    else:
        assert np.all(np.isfinite(m.poses))


# ---------------------------------------------------------------------- CMU files
@pytest.mark.parametrize("name", ["35_01.amc", "02_02.amc", "09_06.amc", "131_04.amc", "13_17.amc"])
def test_cmu_amc(cmu, name):
    m = load(cmu / name)
    assert m.skeleton.n_joints == 31 and m.skeleton.n_end_sites == 7
    assert not m.reference_frame_dropped
    lengths = np.linalg.norm(m.poses.reshape(m.n_frames, -1, 3), axis=2)
    assert np.allclose(lengths, lengths[0], atol=1e-9)
    assert np.all(np.isfinite(m.poses))


def test_cmu_frame_counts(cmu):
    assert load(cmu / "35_01.amc").n_frames == 358
    assert load(cmu / "13_17.amc").n_frames == 4840


def test_amc_and_bvh_of_the_same_capture_agree(cmu):
    """35_01 in two formats: compare geometry, not raw vectors.

    cgspeed's BVH keeps the topology but collapses two segments (the thorax top
    and the wrist) to zero length, and uses its own joint names, so the check
    is on the segments both skeletons have: (1) the same segment lengths and
    (2) the same frame-to-frame distance matrix of the pose vectors built from
    those segments (invariant to any fixed rotation or relabelling), and
    (3) the same end-effector paths (toe tips and ankles relative to the root;
    the legs do not pass through the collapsed segments)
    up to one rigid rotation.
    """
    amc = load(cmu / "35_01.amc")
    bvh = load(cmu / "35_01.bvh")
    assert bvh.reference_frame_dropped and amc.n_frames == bvh.n_frames == 358
    assert np.array_equal(amc.skeleton.parents, bvh.skeleton.parents)
    la, lb = amc.skeleton.bone_lengths[1:], bvh.skeleton.bone_lengths[1:]
    common = (la > 1e-6) & (lb > 1e-6)
    assert common.sum() >= 25
    assert np.allclose(la[common], lb[common], rtol=1e-3)
    Pa = amc.poses.reshape(amc.n_frames, -1, 3)[:, common].reshape(amc.n_frames, -1)
    Pb = bvh.poses.reshape(bvh.n_frames, -1, 3)[:, common].reshape(bvh.n_frames, -1)
    Da, Db = pairwise_distances(Pa), pairwise_distances(Pb)
    assert np.abs(Da - Db).max() < 1e-3 * Da.max()
    # a wrong frame alignment (the reference frame kept) must break the match
    raw = load(cmu / "35_01.bvh", drop_reference_frame=False)
    Pr = raw.poses.reshape(raw.n_frames, -1, 3)[1:, common].reshape(358, -1)
    shifted = load(cmu / "35_01.bvh", drop_reference_frame=False).poses[:-1]
    Ps = shifted.reshape(358, -1, 3)[:, common].reshape(358, -1)
    assert np.allclose(pairwise_distances(Pr), Db)
    assert np.abs(pairwise_distances(Ps) - Da).max() > 1e-2 * Da.max()
    # end-effector paths in the root-removed frame, aligned by one rotation (Kabsch)
    tips = [amc.skeleton.index(n) for n in ("ltoes_end", "rtoes_end", "lfoot", "rfoot")]
    ya = np.concatenate([_root_free_positions(amc)[:, tips].reshape(-1, 3)])
    yb = np.concatenate([_root_free_positions(bvh)[:, tips].reshape(-1, 3)])
    U, _, Vt = np.linalg.svd(yb.T @ ya)
    R = U @ Vt
    assert np.abs(ya @ R.T - yb).max() < 1e-3 * np.abs(ya).max()


def _root_free_positions(m):
    rel = m.poses.reshape(m.n_frames, -1, 3)
    pos = np.zeros((m.n_frames, m.skeleton.n_nodes, 3))
    for i in range(1, m.skeleton.n_nodes):
        pos[:, i] = pos[:, m.skeleton.parents[i]] + rel[:, i - 1]
    return pos
