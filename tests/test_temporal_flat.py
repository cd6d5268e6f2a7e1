"""The RTS smoother (``gkpca.temporal.rts_smooth``) on flat and noise-free columns.

Takes with constant columns, columns held constant over long runs (a spline fill that holds
the nearest value outside the observed frames), cubic columns whose noise estimate is
rounding error, and all-constant takes: the smoother returns finite output, leaves a
constant column as it is, and equals an independent oracle, the least-squares solution of
the same state-space model with no prior on the first state (the exact diffuse smoother).
The gaps evaluation's per-filter rows stay independent when one filter raises.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gkpca import NumericalError, estimate_noise, temporal
from gkpca.evaluation import gaps, methods
from gkpca.evaluation.methods import FILTERS, temporal_outputs


def _column(kind, n, scale, offset, rng):
    t = np.arange(n) / n
    if kind == 0:  # constant
        v = np.full(n, 0.7)
    elif kind == 1:  # held over the first and last thirds, a cubic ramp between
        u = np.clip((t - 1 / 3) * 3, 0, 1)
        v = 0.3 + 1.7 * u * u * (3 - 2 * u)
    elif kind == 2:  # a cubic: its 4th difference (the noise estimate) is rounding error
        v = 0.2 - 1.3 * t + 2.1 * t**2 - 0.9 * t**3
    else:  # a rough walk plus a sine
        v = np.cumsum(rng.normal(0, 0.05, n)) + np.sin(9 * t)
    return offset + scale * v


def _take(kinds, n, scale, offset, seed):
    rng = np.random.default_rng(seed)
    return np.column_stack([_column(k, n, scale, offset, rng) for k in kinds])


def _lsq_smoother(y, fps, r, q):
    """min Σ (y_t - p_t)² / r + Σ w_tᵀ Q⁻¹ w_t over the states s_t = [p_t, v_t], with
    s_t = F s_{t-1} + w_t: the RTS smoother's mean under a prior of unbounded variance."""
    n, dt = len(y), 1.0 / fps
    F = np.array([[1.0, dt], [0.0, 1.0]])
    Q = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    W = np.linalg.inv(np.linalg.cholesky(Q))
    A = np.zeros((n + 2 * (n - 1), 2 * n))
    b = np.zeros(A.shape[0])
    A[np.arange(n), 2 * np.arange(n)] = 1.0 / np.sqrt(r)
    b[:n] = y / np.sqrt(r)
    for t in range(1, n):
        rows = slice(n + 2 * (t - 1), n + 2 * t)
        A[rows, 2 * t : 2 * t + 2] = W
        A[rows, 2 * t - 2 : 2 * t] = -W @ F
    return np.linalg.lstsq(A, b, rcond=None)[0][0::2]


kinds_st = st.lists(st.integers(0, 3), min_size=1, max_size=5)


@settings(derandomize=True, max_examples=40, deadline=None)
@given(
    kinds=kinds_st,
    all_constant=st.booleans(),
    n=st.integers(12, 200),
    scale_exp=st.integers(-6, 6),
    offset=st.floats(-1e3, 1e3),
    seed=st.integers(0, 2**16),
)
def test_rts_default_keeps_flat_columns_and_stays_finite(
    kinds, all_constant, n, scale_exp, offset, seed
):
    if all_constant:
        kinds = [0] * len(kinds)
    X = _take(kinds, n, 10.0**scale_exp, offset, seed)
    Y = temporal.rts_smooth(X, 30.0)
    assert Y.shape == X.shape and np.isfinite(Y).all()
    for j, k in enumerate(kinds):
        if k == 0:
            np.testing.assert_array_equal(Y[:, j], X[:, j])


@settings(derandomize=True, max_examples=25, deadline=None)
@given(
    kinds=kinds_st,
    n=st.integers(12, 120),
    noise_exp=st.integers(-15, 0),
    cutoff=st.floats(0.5, 12.0),
    fps=st.sampled_from([30.0, 120.0]),
    seed=st.integers(0, 2**16),
)
def test_rts_at_any_noise_level_equals_the_least_squares_smoother(
    kinds, n, noise_exp, cutoff, fps, seed
):
    # noise std down to 1e-15 of the motion's scale: the failing case had rounding-level
    # estimates (~1e-15 of the std) on spline-filled columns
    X = _take(kinds, n, 1.0, 0.0, seed)
    s = 10.0**noise_exp
    Y = temporal.rts_smooth(X, fps, noise_std=s, cutoff=cutoff)
    q = s * s * (2 * np.pi * cutoff) ** 4 / fps
    for j, k in enumerate(kinds):
        if k == 0:
            np.testing.assert_array_equal(Y[:, j], X[:, j])
        else:
            want = _lsq_smoother(X[:, j], fps, s * s, q)
            np.testing.assert_allclose(Y[:, j], want, rtol=0, atol=1e-7)


def test_rts_smooths_a_spline_filled_column_whose_noise_is_rounding_error():
    # the gaps evaluation's failure, reduced: a cubic over the whole take next to noisy
    # columns; the pooled noise estimate of the cubic is ~1e-15 of its range
    X = _take([2, 3, 3, 3, 3, 3], 213, 10.0, -35.0, 7)
    s = estimate_noise(X, 30.0)
    assert 0 < s[0] < 1e-12
    Y = temporal.rts_smooth(X, 30.0)
    assert np.isfinite(Y).all()
    fc = temporal.winter_cutoff(X, 30.0, order=2)
    want = _lsq_smoother(X[:, 0], 30.0, s[0] ** 2, s[0] ** 2 * (2 * np.pi * fc) ** 4 / 30.0)
    np.testing.assert_allclose(Y[:, 0], want, rtol=0, atol=1e-6)


#: Each temporal function and the filter rows that need it.
NEEDED_BY = {
    "winter_cutoff": {"Butterworth (Winter)"},
    "butterworth": {"Butterworth (Winter)", "Butterworth (test-tuned)"},
    "savgol": {"Savitzky-Golay (test-tuned)"},
    "gaussian": {"Gaussian (test-tuned)"},
    "rts_smooth": {"RTS smoother"},
}


@pytest.mark.parametrize("name", sorted(NEEDED_BY))
def test_one_raising_filter_blanks_only_its_own_rows(monkeypatch, name):
    t = np.arange(240) / 120.0
    clean = np.c_[np.sin(2 * np.pi * t), np.cos(3 * t), t**2]
    X = clean + np.random.default_rng(3).normal(0, 0.05, clean.shape)
    case = SimpleNamespace(test=clean, fps=120.0)
    config = gaps.GapConfig()
    want, want_grids = temporal_outputs(X, clean, 120.0, config.base)
    butterworth = temporal.butterworth

    def broken(*args, **kwargs):
        raise NumericalError(f"numerical failure in {name}: test\nsecond line")

    monkeypatch.setattr(temporal, name, broken)
    runs = dict(methods.filter_runs(X, clean, 120.0, config.base))
    got = gaps._filters(X, case, config)
    assert list(runs) == list(got) == list(FILTERS)
    for f in FILTERS:
        Z, _, err, _ = got[f]
        if f in NEEDED_BY[name]:
            assert runs[f].output is None and runs[f].grid is None
            assert isinstance(runs[f].exception, NumericalError)
            assert Z is None and err == f"NumericalError: numerical failure in {name}: test"
            continue
        assert runs[f].exception is None and err == "", f
        if name == "winter_cutoff" and f == "Butterworth (test-tuned)":
            # the grid without Winter's cutoff; the output is its best value's
            cuts = [c for c, _ in runs[f].grid]
            assert cuts == sorted(c for c in config.base.butterworth_cutoffs if c < 0.45 * 120)
            best = min(runs[f].grid, key=lambda g: g[1])[0]
            np.testing.assert_array_equal(Z, butterworth(X, 120.0, cutoff=best, order=2))
            continue
        np.testing.assert_array_equal(Z, want[f].poses)
        assert runs[f].output.params == want[f].params
        assert runs[f].grid == want_grids.get(f)
    with pytest.raises(NumericalError, match=name):  # the main section stops at it
        temporal_outputs(X, clean, 120.0, config.base)


def test_gaps_filter_rows_come_from_the_main_section_when_none_raises():
    t = np.arange(240) / 120.0
    clean = np.c_[np.sin(2 * np.pi * t), np.cos(3 * t)]
    X = clean + np.random.default_rng(4).normal(0, 0.05, clean.shape)
    config = gaps.GapConfig()
    want, _ = temporal_outputs(X, clean, 120.0, config.base)
    got = gaps._filters(X, SimpleNamespace(test=clean, fps=120.0), config)
    for f in FILTERS:
        assert got[f][2] == ""
        np.testing.assert_array_equal(got[f][0], want[f].poses)
