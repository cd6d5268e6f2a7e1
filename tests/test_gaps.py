"""Missing values and spikes: every estimator's ``denoise`` takes NaN and returns complete
poses with the masks of what it filled and flagged; observed values are not lost; a motion
with no NaN gives exactly the old result; long gaps on smooth motion are filled better than
interpolation (scipy's CubicSpline and linear interpolation as oracles)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gkpca
from gap_helpers import spline_fill
from gkpca import _core, _missing
from gkpca.mocap import procedural


def _walk(n: int, seed: int) -> np.ndarray:
    return procedural.walking(n_frames=n, seed=seed).poses


@pytest.fixture(scope="module")
def models() -> dict:
    train = _walk(480, 0)
    test = _walk(360, 1)
    sd = float(np.mean(np.std(train, axis=0)))
    kp = gkpca.KernelPCADenoiser(n_components=24).fit(train)
    gk = gkpca.GreedyKernelPCADenoiser(n_components=24, n_basis=200).fit(train)
    pca = gkpca.PCADenoiser(n_components=12).fit(train)
    return {"train": train, "test": test, "sd": sd, "kpca": kp, "greedy": gk, "pca": pca}


def _gap(X: np.ndarray, t0: int, length: int, cols: list[int]) -> np.ndarray:
    Y = X.copy()
    Y[t0 : t0 + length, cols] = np.nan
    return Y


def _rms(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a[mask] - b[mask]) ** 2)))


@pytest.mark.parametrize("name", ["kpca", "greedy", "pca"])
def test_no_nan_gives_exactly_the_result_of_the_path_without_gap_filling(models, name):
    est = models[name]
    X = models["test"] + np.random.default_rng(3).normal(
        0, 0.05 * models["sd"], models["test"].shape
    )
    Z = est.denoise(X)
    if name == "pca":
        old = est._model.denoise(X)
    else:
        old, _ = est._denoise_frames(X, est._denoise_samples)
    assert np.array_equal(Z.view(np.uint64), old.view(np.uint64))
    info = est.denoise_info_
    assert info.filled.shape == X.shape and not info.filled.any() and not info.outliers.any()


@pytest.mark.parametrize("name", ["kpca", "greedy", "pca"])
def test_every_estimator_fills_nan_and_reports_what_it_filled(models, name):
    est, clean = models[name], models["test"]
    Y = _gap(clean, 100, 40, [30, 31, 32])
    Y = _gap(Y, 0, 5, list(range(Y.shape[1])))  # whole frames at the start
    Y = _gap(Y, 340, 20, [60, 61, 62, 3, 4, 5])  # several joints at the end
    Z = est.denoise(Y)
    assert Z.shape == Y.shape and np.all(np.isfinite(Z))
    assert np.array_equal(est.denoise_info_.filled, np.isnan(Y))


def test_a_long_gap_is_filled_closer_than_linear_and_cubic_interpolation(models):
    clean = models["test"]
    # two limb joints that move (not the root's travel, which no pose model predicts)
    amp = np.std(clean, axis=0).reshape(-1, 3).max(axis=1)
    limbs = np.flatnonzero((amp > 0.3) & (amp < 1.5))[:2]
    cols = [3 * j + c for j in limbs for c in range(3)]
    Y = _gap(clean, 150, 60, cols)
    m = np.isnan(Y)
    filled, gaps = _missing.complete(models["greedy"]._model, Y)
    assert np.array_equal(gaps.filled, m)
    lin = _core.interpolate_gaps(Y)
    e, e_lin, e_cs = _rms(filled, clean, m), _rms(lin, clean, m), _rms(spline_fill(Y), clean, m)
    assert e < 0.75 * min(e_lin, e_cs), (e, e_lin, e_cs)


@settings(derandomize=True, max_examples=15, deadline=None)
@given(
    t0=st.integers(0, 330),
    length=st.integers(1, 80),
    joint=st.integers(0, 36),
    spikes=st.lists(st.tuples(st.integers(0, 359), st.integers(0, 36)), max_size=6),
)
def test_nothing_observed_and_unflagged_is_lost(models, t0, length, joint, spikes):
    """Every observed value the detector does not flag comes back exactly (the engine's
    completion), and after de-noising stays within the noise level of its input."""
    clean, sd = models["test"], models["sd"]
    noise = 0.02 * sd
    X = clean + np.random.default_rng(t0 * 131 + length).normal(0, noise, clean.shape)
    # spikes on the skeleton's segments (not the root's travel), along the segment: a spike
    # that keeps a segment's length looks like motion to the detector (robust/detect.rs)
    amp = np.std(clean, axis=0).reshape(-1, 3).max(axis=1)
    size = np.linalg.norm(clean.reshape(clean.shape[0], -1, 3), axis=2).min(axis=0)
    limbs = np.flatnonzero((amp < 1.5) & (size > 0))
    spikes = [(t, int(limbs[j % limbs.size])) for t, j in spikes]
    for t, j in spikes:
        seg = clean[t, 3 * j : 3 * j + 3]
        X[t, 3 * j : 3 * j + 3] += 20 * np.sqrt(3) * noise * seg / np.linalg.norm(seg)
    Y = _gap(X, t0, length, [3 * joint, 3 * joint + 1, 3 * joint + 2])
    filled, gaps = _missing.complete(
        models["greedy"]._model, Y, robust=True, noise_std=np.full(Y.shape[1], noise)
    )
    keep = ~np.isnan(Y) & ~gaps.outliers
    assert np.array_equal(filled[keep], Y[keep])
    assert np.all(np.isfinite(filled))
    for t, j in spikes:  # every spike is flagged (or missing)
        assert gaps.outliers[t, 3 * j] or np.isnan(Y[t, 3 * j])
    # clean joints flagged: at most 1 % of them
    spiked = np.zeros(Y.shape, bool)
    for t, j in spikes:
        spiked[t, 3 * j : 3 * j + 3] = True
    clean_obs = ~np.isnan(Y) & ~spiked
    assert gaps.outliers[clean_obs].mean() <= 0.01
    # de-noised (PCA, frame by frame): frames with nothing missing come out as without gaps
    est = models["pca"]
    Z = est.denoise(Y)
    whole = ~np.isnan(Y).any(axis=1)
    assert np.array_equal(Z[whole], est.denoise(X)[whole])


def test_spikes_are_flagged_and_replaced_by_the_robust_path(models):
    clean, sd = models["test"], models["sd"]
    noise = 0.01 * sd
    rng = np.random.default_rng(7)
    X = clean + rng.normal(0, noise, clean.shape)
    frames = rng.choice(360, 8, replace=False)
    joints = rng.integers(0, clean.shape[1] // 3, 8)
    for t, j in zip(frames, joints, strict=True):
        X[t, 3 * j : 3 * j + 3] += 10 * noise * rng.choice([-1.0, 1.0], 3)
    est = models["kpca"]
    Z = est.denoise(X, robust=True)
    out = est.denoise_info_.outliers
    hit = np.mean([out[t, 3 * j] for t, j in zip(frames, joints, strict=True)])
    assert hit >= 0.75, hit  # fast synthetic joints raise the detector's scale
    spiked = np.zeros(X.shape, bool)
    for t, j in zip(frames, joints, strict=True):
        spiked[t, 3 * j : 3 * j + 3] = True
    assert out[~spiked].mean() <= 0.01
    # the spiked values come back near the clean motion, far nearer than the spikes were
    assert _rms(Z, clean, spiked) < 0.5 * _rms(X, clean, spiked)
    with pytest.raises(gkpca.InputError, match="robust"):
        est.denoise(X, robust="yes")


def test_bad_input_names_the_problem(models):
    est = models["kpca"]
    Y = models["test"].copy()
    Y[5, 7] = np.inf
    with pytest.raises(gkpca.InputError, match="row 5, column 7"):
        est.denoise(Y)
    with pytest.raises(gkpca.InputError, match="missing"):
        est.denoise(np.full((20, Y.shape[1]), np.nan))
    with pytest.raises(gkpca.InputError, match="features"):
        est.denoise(np.full((20, Y.shape[1] - 3), np.nan))


def test_motion_denoiser_fills_gaps_and_keeps_bone_lengths(cmu_dir):
    """On real walking (fit on 35_01, gaps in 35_02): the filled joints are closer to the
    truth than cubic-spline interpolation, and their bones keep the input's lengths."""
    from gkpca import mocap

    train = mocap.load(cmu_dir / "35_01.bvh").poses
    test = mocap.load(cmu_dir / "35_02.bvh").poses[:400]
    est = gkpca.MotionDenoiser(fps=120.0).fit(train)
    Y = _gap(test, 120, 60, [24, 25, 26, 27, 28, 29])
    Z = est.denoise(Y)
    m = np.isnan(Y)
    assert np.array_equal(est.denoise_info_.filled, m)
    assert _rms(Z, test, m) < _rms(spline_fill(Y), test, m)
    n = Z.shape[0]
    lz = np.linalg.norm(Z.reshape(n, -1, 3), axis=2)[120:180, 8:10]
    lt = np.median(np.linalg.norm(test.reshape(n, -1, 3), axis=2)[:, 8:10], axis=0)
    assert np.allclose(lz, lt, rtol=0.02)
    # no NaN: the hook hands the motion through untouched
    X, gaps = _missing.motion_fill(est, test, False)
    assert X is test and gaps is None
