"""The noise beyond the clean motion's own high frequencies, and the default de-noiser on the
user's path (noise written as BVH, so projected onto the rigid skeleton).

Clean capture has high frequencies of its own; at 0.02 × sd they are as large as the added
noise, and the plain estimate reads them as noise (up to 2 × on the Bandai walk). With
``clean=`` (the training motion) ``gkpca.estimate_noise`` leaves them out. Bounds measured by
``bench/user_path.py`` and the scan in this file's tests: the median over coordinates of the
excess estimate is within 0.89-1.16 × the truth on every pair, level and seed tried.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gkpca
from gkpca import InputError
from mocap_helpers import REPO

DATA = Path(os.environ.get("GKPCA_DATA", REPO.parent / "shared" / "data"))

#: (training clip, test clip) pairs of one rig: another trial, another subject, Bandai walks.
PAIRS = (
    ("cmu/35_01.bvh", "cmu/35_02.bvh"),
    ("cmu/35_01.bvh", "cmu/07_01.bvh"),
    ("bandai/dataset-1_walk-left_normal_001.bvh", "bandai/dataset-1_walk_happy_001.bvh"),
    ("bandai/dataset-1_walk_happy_001.bvh", "bandai/dataset-1_walk-left_normal_001.bvh"),
)


def _need_data() -> None:
    if not all((DATA / p).is_file() for pair in PAIRS for p in pair):
        msg = f"shared clips not found at {DATA} (set GKPCA_DATA)"
        if os.environ.get("GKPCA_REQUIRE_DATA") == "1":
            pytest.fail(msg)
        pytest.skip(msg)


@functools.cache
def _motion(name: str):
    return gkpca.mocap.load(DATA / name)


def _noisy(motion, std: float, seed: int, skeleton: bool) -> np.ndarray:
    """The clip plus i.i.d. pose noise; with ``skeleton`` projected onto the rigid skeleton
    as a BVH written by ``gkpca noise`` holds it (``Motion.with_poses``)."""
    X = motion.poses + np.random.default_rng(seed).normal(0.0, std, motion.poses.shape)
    return motion.with_poses(X).poses if skeleton else X


# ------------------------------------------------------------------ the estimate
def _excess_oracle(X: np.ndarray, fps: float, C: np.ndarray) -> np.ndarray:
    """The module docs' formula in NumPy, from ``estimate_noise`` alone."""
    est = gkpca.estimate_noise

    def coarse(A):
        return np.sqrt(0.5 * (est(A[0::2], fps) ** 2 + est(A[1::2], fps) ** 2))

    c1, c2 = est(C, fps), coarse(C)
    rho = np.where(c2 > 0, np.minimum(c1 / np.where(c2 > 0, c2, 1.0), 1.0), 0.0)
    s, c = est(X, fps), coarse(X)
    floor = rho * np.sqrt(np.maximum(c**2 - s**2, 0.0))
    return np.sqrt(np.maximum(s**2 - floor**2, 0.0))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(16, 300), d=st.integers(1, 12))
def test_excess_estimate_follows_its_formula(seed, n, d):
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None] / 30.0
    C = np.sin(t * rng.uniform(1, 40, d)) + rng.normal(0, 0.01, (n, d))
    X = np.sin(t * rng.uniform(1, 40, d) + 1.0) + rng.normal(0, rng.uniform(0, 0.2), (n, d))
    got = gkpca.estimate_noise(X, fps=30.0, clean=C)
    np.testing.assert_allclose(got, _excess_oracle(X, 30.0, C), rtol=1e-12, atol=1e-15)
    rho = gkpca.noise_floor_ratio(C, fps=30.0)
    assert rho.shape == (d,) and np.all((rho >= 0) & (rho <= 1))


def test_excess_estimate_refuses_mismatched_or_short_input():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(40, 3))
    with pytest.raises(InputError, match="clean has 4 coordinates per frame, X has 3"):
        gkpca.estimate_noise(X, clean=rng.normal(size=(40, 4)))
    with pytest.raises(InputError, match="clean has 10 frames"):
        gkpca.estimate_noise(X, clean=rng.normal(size=(10, 3)))
    with pytest.raises(InputError, match="at least 16 frames"):
        gkpca.estimate_noise(X[:12], clean=rng.normal(size=(40, 3)))
    with pytest.raises(InputError, match="NaN|finite"):
        gkpca.noise_floor_ratio(np.full((40, 3), np.nan))


@settings(max_examples=24, deadline=None)
@given(
    pair=st.sampled_from(PAIRS),
    level=st.sampled_from((0.02, 0.05, 0.1, 0.25, 0.5, 1.0)),
    seed=st.integers(0, 2**31 - 1),
    skeleton=st.booleans(),
)
def test_excess_estimate_reads_the_added_noise_on_real_clips(pair, level, seed, skeleton):
    _need_data()
    train, test = _motion(pair[0]), _motion(pair[1])
    fps = 1.0 / test.frame_time
    std = level * float(train.poses.std(0).mean())
    X = _noisy(test, std, seed, skeleton)
    true = np.sqrt(np.mean((X - test.poses) ** 2, axis=0))
    live = true > 1e-6 * std  # coordinates the skeleton projection left some noise on
    r = gkpca.estimate_noise(X, fps=fps, clean=train.poses)[live] / true[live]
    assert 0.8 <= np.median(r) <= 1.25, np.median(r)


@pytest.mark.parametrize("pair", PAIRS)
def test_a_clean_take_reads_far_less_than_the_plain_estimate(pair):
    _need_data()
    train, test = _motion(pair[0]), _motion(pair[1])
    fps = 1.0 / test.frame_time
    plain = gkpca.estimate_noise(test.poses, fps=fps)
    excess = gkpca.estimate_noise(test.poses, fps=fps, clean=train.poses)
    assert np.all(excess <= plain + 1e-15)
    assert np.sqrt(np.mean(excess**2)) < 0.7 * np.sqrt(np.mean(plain**2))


# ------------------------------------------------------------------ never worse
@functools.cache
def _fitted(name: str) -> gkpca.MotionDenoiser:
    m = _motion(name)
    return gkpca.MotionDenoiser(fps=1.0 / m.frame_time).fit(m.poses)


def _mse(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.mean(np.sum((A - B) ** 2, axis=1)))


@settings(max_examples=12, deadline=None)
@given(
    pair=st.sampled_from(PAIRS[:3]),
    level=st.sampled_from((0.02, 0.03, 0.05, 0.1, 0.25, 0.5, 1.0)),
    seed=st.integers(0, 2**31 - 1),
)
def test_default_never_makes_a_bvh_take_worse(pair, level, seed):
    """fit on one clip, noise written as BVH (projected onto the skeleton), de-noise: the
    output is closer to the clean clip than the noisy take, at every level."""
    _need_data()
    model = _fitted(pair[0])
    test = _motion(pair[1])
    std = level * model.train_sd_
    X = _noisy(test, std, seed, skeleton=True)
    Z = model.denoise(X)
    assert _mse(Z, test.poses) <= _mse(X, test.poses), model.denoise_info_.setting
