"""The engine's spike detector through its binding (``_core.detect_outliers``).

The oracle is the spike itself: a smooth motion with one joint moved far from its path on one
frame must have that joint flagged there, and hardly anything else; its score is the
displacement over the noise of a cubic prediction from the frames around it.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st

from gkpca import InputError, _core

SIGMA = 0.01
JOINTS = 5


def _motion(n: int, seed: int) -> np.ndarray:
    """Slow sinusoids (periods of 80-200 frames) per value plus i.i.d. noise at SIGMA."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None]
    period = rng.uniform(80, 200, 3 * JOINTS)
    phase = rng.uniform(0, 2 * np.pi, 3 * JOINTS)
    clean = rng.uniform(0.5, 1.5, 3 * JOINTS) * np.sin(2 * np.pi * t / period + phase)
    return clean + rng.normal(0, SIGMA, clean.shape)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 10_000),
    frac=st.floats(0.05, 0.95),
    joint=st.integers(0, JOINTS - 1),
    magnitude=st.floats(12, 40),
)
def test_a_spike_is_flagged_on_its_joint_and_frame_only(seed, frac, joint, magnitude):
    n = 300
    x = _motion(n, seed)
    t = int(20 + frac * (n - 41))  # the score's median window lies inside the take
    sign = np.random.default_rng(seed + 1).choice([-1.0, 1.0], 3)
    x[t, 3 * joint : 3 * joint + 3] += sign * magnitude * SIGMA
    flags, score, passes = _core.detect_outliers(x, np.full(3 * JOINTS, SIGMA))
    assert flags.shape == x.shape and score.shape == (n, JOINTS) and passes >= 1
    assert flags[t, 3 * joint : 3 * joint + 3].all()
    joint_flags = flags.reshape(n, JOINTS, 3).any(axis=2)
    assert joint_flags.sum() - 1 <= 0.01 * (n * JOINTS - 1)
    # with thresholds above it nothing is flagged, and the spike's score is as documented
    high = {"threshold": 1e6, "rigid_threshold": 1e6}
    none, score, _ = _core.detect_outliers(x, np.full(3 * JOINTS, SIGMA), **high)
    assert not none.any()
    assert score[t, joint] == pytest.approx(_score(x, t, joint), rel=1e-3)
    assert score[t, joint] > 0.5 * magnitude / CUBIC_FACTOR


#: The leave-one-out cubic through frames t-2, t-1, t+1, t+2 and its noise factor.
CUBIC = np.array([-1 / 6, 2 / 3, 2 / 3, -1 / 6])
CUBIC_FACTOR = np.sqrt(1 + (CUBIC**2).sum())


def _score(x: np.ndarray, t: int, joint: int, half: int = 15) -> float:
    """The documented score of an interior frame: the distance to the cubic prediction in
    noise radii over the prediction's noise factor, over the running median of that raw
    score (2 * half + 1 frames) divided by the median of pure noise's raw score (a chi
    variable with 3 degrees of freedom over sqrt(3)), never below 1."""
    cols = slice(3 * joint, 3 * joint + 3)

    def raw(u: int) -> float:
        pred = CUBIC @ x[[u - 2, u - 1, u + 1, u + 2], cols]
        return float(np.linalg.norm(x[u, cols] - pred) / (np.sqrt(3) * SIGMA * CUBIC_FACTOR))

    noise_median = scipy.stats.chi(3).median() / np.sqrt(3)
    local = np.median([raw(u) for u in range(t - half, t + half + 1)]) / noise_median
    return raw(t) / max(local, 1.0)


def test_a_threshold_above_the_spike_flags_nothing_and_nan_is_never_flagged():
    x = _motion(200, 3)
    x[100, 0:3] += 30 * SIGMA
    x[50:60, 3:6] = np.nan
    noise = np.full(3 * JOINTS, SIGMA)
    flags, _, _ = _core.detect_outliers(x, noise)
    assert flags[100, 0:3].all() and not flags[50:60, 3:6].any()
    # every joint here changes length: `threshold` applies, not `rigid_threshold`
    high, _, _ = _core.detect_outliers(x, noise, threshold=1e6)
    assert not high.any()


def test_bad_noise_is_an_error_naming_it():
    x = _motion(50, 0)
    with pytest.raises(InputError, match="noise_std"):
        _core.detect_outliers(x, np.full(3, SIGMA))
    with pytest.raises(InputError, match="threshold"):
        _core.detect_outliers(x, np.full(3 * JOINTS, SIGMA), threshold=-1.0)
