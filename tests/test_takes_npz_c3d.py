""".npz takes (save_npz / load_npz, the command line by suffix) and C3D markers (load_c3d)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.cli_helpers import one_error_line, run

from gkpca import PCADenoiser, mocap, noise
from gkpca.batch import save_motion
from gkpca.mocap import MocapFormatError, load_npz, save_npz


@settings(derandomize=True, max_examples=25, deadline=None)
@given(
    st.integers(1, 40),
    st.integers(1, 6),
    st.floats(1e-3, 1.0),
    st.integers(0, 2**31),
)
def test_npz_round_trip_keeps_poses_nan_mask_names_and_frame_time(n, nj, ft, seed):
    import tempfile
    from pathlib import Path

    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, 3 * nj))
    mask = rng.random((n, nj)) < 0.3
    mask = np.repeat(mask, 3, axis=1)
    X[mask] = np.nan
    filled_only = mask & (rng.random(mask.shape) < 0.5)  # mask may cover observed values too
    X[filled_only] = 1.5
    names = [f"j{i} é" for i in range(nj)]
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "t.npz"
        save_npz(p, X, mask=mask, frame_time=ft, joint_names=names, meta={"seed": seed})
        t = load_npz(p)
    assert np.array_equal(t.poses, X, equal_nan=True)
    assert np.array_equal(t.mask, mask)
    assert t.frame_time == ft and t.joint_names == names
    assert t.columns[:3] == [f"{names[0]}.{a}" for a in "xyz"]
    assert t.meta == {"seed": seed}


def _write(path, **arrays):
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


GOOD = {
    "poses": np.zeros((4, 6)),
    "mask": np.zeros((4, 6), dtype=bool),
    "frame_time": np.float64(0.01),
    "joint_names": np.array(["a", "b"]),
}


@pytest.mark.parametrize(
    "change, message",
    [
        ({"poses": None}, "missing key 'poses'"),
        ({"frame_time": None}, "missing key 'frame_time'"),
        ({"poses": np.zeros((4, 5))}, "multiple of 3"),
        ({"mask": np.zeros((4, 3), dtype=bool)}, "key 'mask'"),
        ({"mask": np.zeros((4, 6))}, "key 'mask' must be boolean"),
        ({"frame_time": np.float64(-1)}, "key 'frame_time'"),
        ({"joint_names": np.array(["a"])}, "key 'joint_names'"),
        ({"poses": np.full((4, 6), np.nan)}, "where 'mask' is False"),
        ({"poses": np.full((4, 6), np.inf)}, "infinite"),
        ({"format": np.array("other")}, "format"),
    ],
)
def test_bad_npz_files_get_an_error_naming_the_file_and_key(tmp_path, change, message):
    arrays = {**GOOD, **change}
    arrays = {k: v for k, v in arrays.items() if v is not None}
    p = tmp_path / "bad.npz"
    _write(p, **arrays)
    with pytest.raises(MocapFormatError, match=message) as exc:
        load_npz(p)
    assert str(p) in str(exc.value)


def test_not_an_archive_and_pickles_are_refused(tmp_path):
    p = tmp_path / "x.npz"
    p.write_text("hello")
    with pytest.raises(MocapFormatError, match="not an .npz archive"):
        load_npz(p)
    _write(p, **{**GOOD, "joint_names": np.array([object(), object()], dtype=object)})
    with pytest.raises(MocapFormatError, match=str(p)):
        load_npz(p)


def test_save_npz_refuses_a_nan_outside_the_mask_and_leaves_no_file(tmp_path):
    X = np.zeros((3, 3))
    X[1, 1] = np.nan
    p = tmp_path / "t.npz"
    with pytest.raises(ValueError, match="row 1, column 1"):
        save_npz(p, X, mask=np.zeros((3, 3), dtype=bool))
    assert not p.exists() and list(tmp_path.iterdir()) == []


def test_a_motion_saved_as_npz_has_its_poses_names_and_rate():
    import tempfile
    from pathlib import Path

    walk = mocap.procedural.walking(n_frames=20, seed=0)
    with tempfile.TemporaryDirectory() as d:
        save_motion(walk, Path(d) / "w.npz")
        t = load_npz(Path(d) / "w.npz")
    assert np.array_equal(t.poses, walk.poses) and not t.mask.any()
    assert t.columns == walk.pose_columns and t.fps == walk.fps
    assert t.joint_names == [walk.skeleton.names[i] for i in walk.pose_nodes]


def test_cli_denoises_an_npz_take_to_npz_and_refuses_bvh(capsys, tmp_path):
    walk = mocap.procedural.walking(n_frames=120, seed=0)
    model = tmp_path / "m.gkpca"
    PCADenoiser(n_components=6).fit(walk.poses).save(model)
    Xs, _ = noise.add_spikes(walk.poses, 0.05, 0.5, seed=1)
    take = tmp_path / "in.npz"
    save_npz(take, Xs, frame_time=walk.frame_time, columns=walk.pose_columns)
    out = tmp_path / "out.npz"
    code, _, err = run(capsys, "-q", "denoise", take, "-m", model, "-o", out)
    assert code == 0, err
    t = load_npz(out)
    want = PCADenoiser(n_components=6).fit(walk.poses).denoise(Xs)
    assert np.allclose(t.poses, want) and t.columns == walk.pose_columns
    assert t.meta["denoised"]["input"] == str(take)
    bvh = tmp_path / "out.bvh"
    code, _, err = run(capsys, "denoise", take, "-m", model, "-o", bvh)
    assert code == 1 and "no skeleton" in one_error_line(err) and not bvh.exists()


def test_mocap_load_points_npz_to_load_npz(tmp_path):
    with pytest.raises(MocapFormatError, match="load_npz"):
        mocap.load(tmp_path / "x.npz")


# --------------------------------------------------------------------------- C3D
@pytest.fixture
def c3d():
    return pytest.importorskip("c3d", reason="the optional extra gkpca[c3d] is not installed")


def _write_c3d(c3d, path, points, labels, rate=100.0, invalid=()):
    """A C3D file written by the c3d package: points (frames, markers, 3)."""
    w = c3d.Writer(point_rate=rate)
    for f, P in enumerate(points):
        block = np.zeros((P.shape[0], 5), dtype=np.float32)
        block[:, :3] = P
        for ff, m in invalid:
            if ff == f:
                block[m, 3] = -1.0  # the C3D "invalid marker" residual
        w.add_frames([(block, np.zeros((0, 0), dtype=np.float32))])
    w.set_point_labels(labels)
    with open(path, "wb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "No analog data found in file."
        w.write(fh)


def test_c3d_markers_map_to_root_relative_3_blocks_with_missing_as_nan(tmp_path, c3d):
    rng = np.random.default_rng(0)
    n, labels = 12, ["LASI", "RASI", "LKNE", "RKNE"]
    pts = rng.uniform(-500, 500, size=(n, 4, 3)).round(1)
    p = tmp_path / "walk.c3d"
    _write_c3d(c3d, p, pts, labels, rate=120.0, invalid=[(3, 2), (5, 0)])
    t = mocap.load_c3d(p, root=["LASI", "RASI"], markers=["LKNE", "RKNE"], scale=0.001)
    assert t.poses.shape == (n, 6) and t.joint_names == ["LKNE", "RKNE"]
    assert t.fps == pytest.approx(120.0)
    origin = pts[:, :2].mean(axis=1)
    want = ((pts[:, 2:] - origin[:, None]) * 0.001).reshape(n, 6)
    ok = ~t.mask
    assert np.allclose(t.poses[ok], want[ok], atol=1e-6)  # float32 in the file
    missing = np.zeros((n, 2), dtype=bool)
    missing[3, 0] = True  # LKNE invalid in frame 3
    missing[5, :] = True  # a root marker invalid: the whole frame
    assert np.array_equal(t.mask, np.repeat(missing, 3, axis=1))
    assert np.array_equal(np.isnan(t.poses), t.mask)


def test_c3d_without_root_is_the_lab_positions_and_unknown_labels_are_named(tmp_path, c3d):
    pts = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3)
    p = tmp_path / "m.c3d"
    _write_c3d(c3d, p, pts, ["A", "B", "C"])
    t = mocap.load_c3d(p)
    assert np.allclose(t.poses, pts.reshape(2, 9))
    with pytest.raises(MocapFormatError, match="root marker 'PELVIS'.*A, B, C"):
        mocap.load_c3d(p, root=["PELVIS"])
    bad = tmp_path / "bad.c3d"
    bad.write_bytes(b"\x00" * 100)
    with pytest.raises(MocapFormatError, match="bad.c3d"):
        mocap.load_c3d(bad)
