"""gkpca.metrics against plain NumPy formulas, and the properties an error measure must have."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from gkpca import metrics
from gkpca.mocap import procedural

finite = st.floats(-100, 100, allow_nan=False, allow_infinity=False)


@st.composite
def position_pairs(draw):
    F = draw(st.integers(3, 12))
    J = draw(st.integers(1, 6))
    A = draw(arrays(np.float64, (F, J, 3), elements=finite))
    B = draw(arrays(np.float64, (F, J, 3), elements=finite))
    return A, B


@pytest.fixture(scope="module")
def walks():
    clean = procedural.walking(n_frames=60, seed=0)
    rng = np.random.default_rng(1)
    noisy = clean.with_poses(clean.poses + rng.normal(0, 0.3, clean.poses.shape))
    return clean, noisy


@given(position_pairs())
def test_joint_errors_match_numpy(pair):
    A, B = pair
    oracle = np.sqrt(np.sum((A - B) ** 2, axis=2))
    assert np.allclose(metrics.joint_errors(A, B), oracle)
    assert np.allclose(metrics.joint_errors(A.reshape(len(A), -1), B.reshape(len(B), -1)), oracle)
    assert metrics.mpjpe(A, B) == pytest.approx(oracle.mean())


@given(position_pairs(), st.floats(0.01, 100))
def test_errors_are_symmetric_zero_on_equal_and_scale_equivariant(pair, c):
    A, B = pair
    assert np.allclose(metrics.joint_errors(A, B), metrics.joint_errors(B, A))
    assert np.all(metrics.joint_errors(A, A) == 0)
    assert np.allclose(metrics.joint_errors(c * A, c * B), c * metrics.joint_errors(A, B))
    shift = np.array([3.0, -7.0, 11.0])
    assert np.allclose(metrics.joint_errors(A + shift, B + shift), metrics.joint_errors(A, B))
    fps = 30.0
    e = metrics.acceleration_errors(A, B, fps)
    assert np.allclose(e, metrics.acceleration_errors(B, A, fps))
    assert metrics.acceleration_error(A, A, fps) == 0
    assert np.allclose(metrics.acceleration_errors(c * A, c * B, fps), c * e)
    bl = metrics.bone_length_error(A.reshape(len(A), -1), B.reshape(len(B), -1))
    assert np.allclose(bl, metrics.bone_length_error(B.reshape(len(B), -1), A.reshape(len(A), -1)))
    assert np.allclose(
        metrics.bone_length_error(c * A.reshape(len(A), -1), c * B.reshape(len(B), -1)), c * bl
    )


@given(position_pairs(), st.floats(1, 240))
def test_acceleration_matches_second_differences(pair, fps):
    A, B = pair
    acc = np.linalg.norm(np.diff(A, n=2, axis=0), axis=2) * fps**2
    assert np.allclose(metrics.accelerations(A, fps), acc)
    assert metrics.mean_acceleration(A, fps) == pytest.approx(acc.mean())
    err = np.linalg.norm(np.diff(A, n=2, axis=0) - np.diff(B, n=2, axis=0), axis=2) * fps**2
    assert np.allclose(metrics.acceleration_errors(A, B, fps), err)
    # a drift linear in time has no acceleration: it leaves the jitter error unchanged
    t = np.arange(len(A), dtype=float)[:, None, None]
    drift = t * np.array([0.5, -1.0, 2.0])
    assert np.allclose(metrics.acceleration_errors(A + drift, B, fps), err, atol=1e-6 * fps**2)


@given(st.integers(1, 8), st.integers(1, 5), st.integers(0, 2**32 - 1))
def test_bone_lengths_are_block_norms(F, K, seed):
    rng = np.random.default_rng(seed)
    X, Y = rng.normal(size=(F, 3 * K)), rng.normal(size=(F, 3 * K))
    LX = np.array([[np.linalg.norm(X[f, 3 * k : 3 * k + 3]) for k in range(K)] for f in range(F)])
    LY = np.array([[np.linalg.norm(Y[f, 3 * k : 3 * k + 3]) for k in range(K)] for f in range(F)])
    assert np.allclose(metrics.bone_lengths(X), LX)
    assert np.allclose(metrics.bone_length_errors(X, Y), np.abs(LX - LY))
    assert np.allclose(metrics.bone_length_error(X, Y), np.abs(LX - LY).mean(axis=0))
    # turning every bone leaves its length: no bone-length error
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    turned = (X.reshape(F, K, 3) @ Q.T).reshape(F, -1)
    assert np.allclose(metrics.bone_length_errors(turned, X), 0, atol=1e-12)


def test_motions_use_root_relative_positions(walks):
    clean, noisy = walks
    # independent: world positions minus the root, turned into the root's axes
    W = clean.positions - clean.positions[:, :1]
    local = np.einsum("fji,fnj->fni", clean.rotations[:, 0], W)[:, 1:]
    assert np.allclose(metrics.joint_positions(clean), local, atol=1e-9)
    assert np.allclose(metrics.joint_positions(clean.poses, layout=clean), local, atol=1e-9)
    e = metrics.joint_errors(noisy, clean)
    assert e.shape == (60, 37) and e.mean() > 0
    assert np.allclose(metrics.joint_errors(noisy.poses, clean.poses, layout=clean), e)
    # the root trajectory is the same for both: world errors equal root-relative ones
    assert np.allclose(metrics.joint_errors(noisy, clean, world=True)[:, 1:], e, atol=1e-9)


def test_millimetres_from_the_motion_unit(walks):
    clean, noisy = walks
    assert clean.unit_mm == pytest.approx(25.4 / 0.45)
    mm = metrics.joint_errors(noisy, clean, units="mm")
    assert np.allclose(mm, metrics.joint_errors(noisy, clean) * clean.unit_mm)
    assert metrics.acceleration_error(noisy, clean, units="mm") == pytest.approx(
        metrics.acceleration_error(noisy, clean) * clean.unit_mm
    )
    s = metrics.summary(noisy, clean)
    assert s["mpjpe_mm"] == pytest.approx(s["mpjpe"] * clean.unit_mm)
    assert s["acceleration_error"] == pytest.approx(metrics.acceleration_error(noisy, clean))
    assert s["mean_acceleration"] > s["reference_acceleration"]  # noise is jitter
    A = np.zeros((3, 2, 3))
    with pytest.raises(ValueError, match="unit_mm"):
        metrics.joint_errors(A, A, units="mm")
    assert metrics.joint_errors(A + 1, A, units="mm", unit_mm=10)[0, 0] == pytest.approx(
        10 * np.sqrt(3)
    )


def test_fps_defaults_to_the_motions_and_bad_inputs_are_named(walks):
    clean, noisy = walks
    assert metrics.acceleration_error(noisy, clean) == pytest.approx(
        metrics.acceleration_error(noisy, clean, clean.fps)
    )
    A = np.zeros((4, 2, 3))
    with pytest.raises(ValueError, match="fps"):
        metrics.acceleration_error(A, A)
    with pytest.raises(ValueError, match="shape"):
        metrics.joint_errors(A, np.zeros((4, 3, 3)))
    with pytest.raises(ValueError, match="3 frames"):
        metrics.mean_acceleration(A[:2], 30.0)
    bad = A.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        metrics.joint_errors(bad, A)
    with pytest.raises(ValueError, match="multiple of 3"):
        metrics.joint_errors(np.zeros((2, 4)), np.zeros((2, 4)))
