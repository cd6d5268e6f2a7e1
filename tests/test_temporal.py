"""Temporal filters (``gkpca.temporal``) against scipy and independent NumPy oracles.

Butterworth (design and zero-lag filtering), Savitzky–Golay and Gaussian smoothing equal
scipy's ``butter``/``sosfiltfilt``, ``savgol_filter`` and ``ndimage.gaussian_filter1d`` to
1e-10 (relative to the signal's largest value); Winter's cutoff equals the same procedure
written here on top of scipy; the RTS smoother equals a plain NumPy Kalman/RTS written here.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.ndimage as nd
import scipy.signal as ss
from hypothesis import given, settings
from hypothesis import strategies as st

from gkpca import InputError, _core, temporal

TOL = 1e-10


def _signal(n, d, seed):
    """A random walk plus a sine: drifting, smooth and rough parts (deterministic)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)[:, None]
    return np.cumsum(rng.normal(size=(n, d)), axis=0) + 5 * np.sin(t / 7.0 + np.arange(d))


def _rel(a, b):
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


# ---------------------------------------------------------------- Butterworth


@given(
    order=st.integers(1, 8),
    frac=st.floats(0.005, 0.95),
    fps=st.sampled_from([24.0, 30.0, 60.0, 120.0, 250.0]),
)
def test_butter_sos_equals_scipy(order, frac, fps):
    cutoff = frac * fps / 2
    want = ss.butter(order, cutoff, fs=fps, output="sos")
    got = _core.butter_sos(order, cutoff, fps)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


@given(
    order=st.integers(1, 6),
    frac=st.floats(0.01, 0.95),
    fps=st.sampled_from([30.0, 120.0]),
    extra=st.integers(1, 200),
    d=st.integers(1, 4),
    seed=st.integers(0, 2**16),
)
def test_butterworth_equals_scipy_sosfiltfilt(order, frac, fps, extra, d, seed):
    sos = ss.butter(order, frac * fps / 2, fs=fps, output="sos")
    padlen = 3 * (2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum()))
    X = _signal(padlen + extra, d, seed)
    want = ss.sosfiltfilt(sos, X, axis=0)
    got = temporal.butterworth(X, fps, frac * fps / 2, order)
    assert _rel(got, want) < TOL


def test_butterworth_needs_more_frames_than_scipys_padlen():
    X = _signal(10, 2, 0)
    temporal.butterworth(X, 120.0, 6.0)  # order 2: padlen 9, 10 frames are enough
    with pytest.raises(InputError, match="more than 9"):
        temporal.butterworth(X[:9], 120.0, 6.0)
    with pytest.raises(ValueError):  # scipy agrees
        ss.sosfiltfilt(ss.butter(2, 6.0, fs=120.0, output="sos"), X[:9], axis=0)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"cutoff": 60.0}, "Nyquist"),
        ({"cutoff": 75.0}, "Nyquist"),
        ({"cutoff": 0.0}, "cutoff"),
        ({"cutoff": "fast"}, "auto"),
        ({"cutoff": 6.0, "order": 0}, "order"),
        ({"cutoff": 6.0, "order": 17}, "order"),
        ({"cutoff": 6.0, "fps": -1.0}, "fps"),
    ],
)
def test_butterworth_bad_parameters_are_input_errors(kwargs, match):
    args = {"fps": 120.0, **kwargs}
    with pytest.raises(InputError, match=match):
        temporal.butterworth(_signal(50, 2, 0), **args)


@pytest.mark.parametrize(
    "f",
    [
        lambda X: temporal.butterworth(X, 120.0, 6.0),
        lambda X: temporal.butterworth(X, 120.0),
        lambda X: temporal.savgol(X, 7),
        lambda X: temporal.gaussian(X, 2.0),
        lambda X: temporal.rts_smooth(X, 120.0),
        lambda X: temporal.winter_cutoff(X, 120.0),
    ],
)
def test_non_finite_input_is_named(f):
    X = _signal(40, 3, 0)
    X[17, 2] = np.nan
    with pytest.raises(InputError, match="row 17, column 2"):
        f(X)


@given(
    a=st.floats(-100, 100),
    b=st.floats(-10, 10),
    order=st.integers(1, 4),
    frac=st.floats(0.1, 0.9),
)
def test_odd_padding_butterworth_preserves_a_linear_trend_away_from_the_ends(a, b, order, frac):
    # The odd extension continues a line as a line, so the zero-lag filter keeps it; near the
    # ends the start-up transient outlasts scipy's short padlen (scipy does the same).
    t = np.arange(900, dtype=float)[:, None]
    X = a + b * t
    Y = temporal.butterworth(X, 120.0, frac * 60.0, order)
    scale = 1 + abs(a) + 900 * abs(b)
    np.testing.assert_allclose(Y[300:600], X[300:600], rtol=0, atol=1e-9 * scale)
    assert np.abs(Y - X).max() < 1e-3 * scale


# ---------------------------------------------------------------- Winter


def _winter_oracle(X, fps, order=2, n_grid=100, fit_from=0.5):
    """Winter's residual analysis written on scipy, to the documented rule."""
    nyq = fps / 2
    step = 0.95 * nyq / n_grid
    grid = step * np.arange(1, n_grid + 1)
    res = np.array(
        [
            np.sqrt(
                np.mean(
                    (X - ss.sosfiltfilt(ss.butter(order, f, fs=fps, output="sos"), X, axis=0)) ** 2
                )
            )
            for f in grid
        ]
    )
    fit = grid >= fit_from * nyq - 1e-12 * nyq
    slope, intercept = np.polyfit(grid[fit], res[fit], 1)
    first = int(np.argmax(fit))
    if res[0] <= intercept:
        return grid[0], intercept
    for k in range(1, first + 1):
        if res[k] <= intercept:
            t = (res[k - 1] - intercept) / (res[k - 1] - res[k])
            return grid[k - 1] + np.clip(t, 0, 1) * step, intercept
    return grid[first], intercept


@settings(max_examples=12)
@given(
    seed=st.integers(0, 2**16),
    noise=st.floats(0.005, 0.5),
    fps=st.sampled_from([30.0, 120.0]),
)
def test_winter_cutoff_equals_the_procedure_on_scipy(seed, noise, fps):
    rng = np.random.default_rng(seed)
    t = np.arange(360) / fps
    X = np.c_[np.sin(2 * np.pi * 1.3 * t), 2 * np.cos(2 * np.pi * 0.7 * t + 1)]
    X = X + rng.normal(0, noise, X.shape)
    fc, info = temporal.winter_analysis(X, fps)
    want_fc, want_a = _winter_oracle(X, fps)
    assert abs(info["intercept"] - want_a) < 1e-9
    assert abs(fc - want_fc) < 1e-8 * fps
    assert 0 < fc < 0.95 * fps / 2


def test_winter_intercept_estimates_white_noise_and_cutoff_rises_as_noise_falls():
    rng = np.random.default_rng(3)
    t = np.arange(1200) / 120.0
    clean = np.c_[np.sin(2 * np.pi * t), np.cos(2 * np.pi * 0.5 * t)]
    cut = []
    for s in (0.2, 0.05, 0.01):
        fc, info = temporal.winter_analysis(clean + rng.normal(0, s, clean.shape), 120.0)
        assert 0.9 * s < info["intercept"] < 1.3 * s
        cut.append(fc)
    assert cut[0] < cut[1] < cut[2]
    assert temporal.butterworth(clean, 120.0, "auto").shape == clean.shape


# ---------------------------------------------------------------- Savitzky–Golay


@st.composite
def _savgol_case(draw):
    w = draw(st.sampled_from([1, 3, 5, 7, 9, 11, 15, 21, 31]))
    p = draw(st.integers(0, min(w - 1, 5)))
    n = draw(st.integers(w, w + 150))
    return w, p, n


@given(case=_savgol_case(), d=st.integers(1, 3), seed=st.integers(0, 2**16))
def test_savgol_equals_scipy_interp_mode(case, d, seed):
    w, p, n = case
    X = _signal(n, d, seed)
    assert _rel(temporal.savgol(X, w, p), ss.savgol_filter(X, w, p, axis=0)) < TOL


def test_savgol_stays_exact_where_scipy_loses_digits():
    # window 101, order 6: scipy's unscaled Vandermonde costs it ~1e-7; the polynomial
    # reproduction property shows which side is right.
    t = np.linspace(-1, 1, 300)[:, None]
    P = 1 - 2 * t + 3 * t**4 - t**6
    assert np.abs(temporal.savgol(P, 101, 6) - P).max() < 1e-12


@given(
    coefs=st.lists(st.floats(-5, 5), min_size=1, max_size=4),
    w=st.sampled_from([5, 9, 13, 21]),
)
def test_savgol_preserves_polynomials_up_to_its_order(coefs, w):
    t = np.linspace(-2, 2, 80)[:, None]
    X = sum(c * t**k for k, c in enumerate(coefs))
    Y = temporal.savgol(X, w, 3)
    np.testing.assert_allclose(Y, X, rtol=0, atol=1e-9 * (1 + np.abs(X).max()))


@pytest.mark.parametrize(
    ("w", "p", "n", "match"),
    [
        (4, 2, 20, "odd"),
        (5, 5, 20, "polyorder"),
        (11, 3, 10, "number of frames"),
        (0, 0, 5, "window_length`: must be a positive odd integer"),
        (-3, 0, 5, "window_length must be a non-negative integer"),
        (5.0, 2, 20, "window_length must be an integer"),
        (5, True, 20, "polyorder must be an integer"),
    ],
)
def test_savgol_bad_parameters_are_input_errors(w, p, n, match):
    with pytest.raises(InputError, match=match):
        temporal.savgol(_signal(n, 2, 0), w, p)


# ---------------------------------------------------------------- Gaussian


@given(
    sigma=st.floats(0.05, 60.0),
    n=st.integers(1, 200),
    d=st.integers(1, 3),
    seed=st.integers(0, 999),
)
def test_gaussian_equals_scipy_gaussian_filter1d(sigma, n, d, seed):
    # Short signals with long kernels exercise the repeated reflection.
    X = _signal(n, d, seed)
    assert _rel(temporal.gaussian(X, sigma), nd.gaussian_filter1d(X, sigma, axis=0)) < TOL


@pytest.mark.parametrize("sigma", [0.0, -1.0, float("nan"), float("inf")])
def test_gaussian_bad_sigma_is_an_input_error(sigma):
    with pytest.raises(InputError, match="sigma"):
        temporal.gaussian(_signal(20, 1, 0), sigma)


# ---------------------------------------------------------------- shared properties


FILTERS = {
    "butterworth": lambda X: temporal.butterworth(X, 120.0, 8.0, n_jobs=NJ[0]),
    "butterworth-auto": lambda X: temporal.butterworth(X, 120.0, n_jobs=NJ[0]),
    "savgol": lambda X: temporal.savgol(X, 9, 3, n_jobs=NJ[0]),
    "gaussian": lambda X: temporal.gaussian(X, 3.0, n_jobs=NJ[0]),
    "rts": lambda X: temporal.rts_smooth(X, 120.0, n_jobs=NJ[0]),
}
NJ = [None]


@pytest.mark.parametrize("name", sorted(FILTERS))
def test_constant_signal_passes_unchanged(name):
    X = np.tile(np.array([[3.5, -2.0, 0.0]]), (64, 1))
    np.testing.assert_allclose(FILTERS[name](X), X, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", sorted(FILTERS))
def test_results_do_not_depend_on_the_thread_count(name):
    X = _signal(300, 7, 4)
    out = []
    for nj in (1, 2, 3):
        NJ[0] = nj
        out.append(FILTERS[name](X))
    NJ[0] = None
    assert all(np.array_equal(out[0], o) for o in out[1:])


# (butterworth-auto and rts share one cutoff / pooled noise over the columns, by design)
@pytest.mark.parametrize("name", ["butterworth", "savgol", "gaussian"])
def test_columns_are_filtered_independently(name):
    X = _signal(200, 4, 5)
    Y = FILTERS[name](X)
    for j in range(4):
        np.testing.assert_array_equal(FILTERS[name](X[:, [j]])[:, 0], Y[:, j])


# ---------------------------------------------------------------- RTS


def _rts_oracle(y, fps, r, q):
    """A plain NumPy constant-velocity Kalman filter and RTS smoother (matrix form)."""
    dt = 1.0 / fps
    F = np.array([[1.0, dt], [0.0, 1.0]])
    H = np.array([[1.0, 0.0]])
    Q = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    kappa = 1e6 * (y.var() + r)
    x = np.array([y[0], 0.0])
    P = np.diag([kappa, kappa / dt**2])
    xs_f, Ps_f, xs_p, Ps_p = [], [], [], []
    for t, yt in enumerate(y):
        if t > 0:
            x = F @ x
            P = F @ P @ F.T + Q
        xs_p.append(x.copy())
        Ps_p.append(P.copy())
        S = (H @ P @ H.T)[0, 0] + r
        K = (P @ H.T)[:, 0] / S
        x = x + K * (yt - x[0])
        P = (np.eye(2) - np.outer(K, H[0])) @ P
        xs_f.append(x.copy())
        Ps_f.append(P.copy())
    xs = xs_f[-1]
    out = [xs[0]]
    for t in range(len(y) - 2, -1, -1):
        C = Ps_f[t] @ F.T @ np.linalg.inv(Ps_p[t + 1])
        xs = xs_f[t] + C @ (xs - xs_p[t + 1])
        out.append(xs[0])
    return np.array(out[::-1])


@settings(max_examples=15)
@given(
    seed=st.integers(0, 2**16),
    r=st.floats(0.01, 1.0),
    q=st.floats(1e-2, 1e4),
    fps=st.sampled_from([30.0, 120.0]),
)
def test_rts_equals_a_numpy_kalman_rts(seed, r, q, fps):
    X = _signal(150, 2, seed) * 0.1
    got = temporal.rts_smooth(X, fps, noise_std=r, process_std=np.sqrt(q))
    for j in range(2):
        want = _rts_oracle(X[:, j], fps, r * r, q)
        assert _rel(got[:, j], want) < 1e-7


def test_rts_huge_process_noise_follows_the_input():
    X = _signal(200, 3, 1)
    Y = temporal.rts_smooth(X, 120.0, noise_std=0.1, process_std=1e9)
    np.testing.assert_allclose(Y, X, rtol=0, atol=1e-6 * np.abs(X).max())


def test_rts_tiny_process_noise_gives_the_least_squares_line():
    rng = np.random.default_rng(2)
    t = np.arange(300) / 120.0
    X = np.c_[2 + 0.5 * t, -1 - 3 * t] + rng.normal(0, 0.3, (300, 2))
    Y = temporal.rts_smooth(X, 120.0, noise_std=0.3, process_std=1e-9)
    line = np.polynomial.polynomial.polyval(t, np.polynomial.polynomial.polyfit(t, X, 1)).T
    np.testing.assert_allclose(Y, line, rtol=0, atol=1e-5)


def test_rts_default_process_noise_matches_the_butterworth_pass_band():
    # q = r dt (2π fc)⁴: the smoother's steady-state gain is 1/2 at fc, like the zero-lag
    # order-2 Butterworth (|H|² = 1/(1 + (f/fc)⁴)); compare the two on a sine at fc.
    fps, fc = 120.0, 5.0
    t = np.arange(2400) / fps
    X = np.sin(2 * np.pi * fc * t)[:, None]
    Y = temporal.rts_smooth(X, fps, noise_std=0.1, cutoff=fc)
    B = temporal.butterworth(X, fps, fc)
    mid = slice(600, 1800)
    gain = lambda Z: np.abs(Z[mid, 0]).max()  # noqa: E731
    assert abs(gain(Y) - 0.5) < 0.05
    assert abs(gain(B) - 0.5) < 0.05


def test_rts_zero_noise_std_passes_unchanged_and_bad_lengths_are_errors():
    X = _signal(60, 3, 0)
    assert np.array_equal(temporal.rts_smooth(X, 120.0, noise_std=0.0, process_std=1.0), X)
    with pytest.raises(InputError, match="one per coordinate"):
        temporal.rts_smooth(X, 120.0, noise_std=[0.1, 0.2])
    with pytest.raises(InputError, match="noise_std"):
        temporal.rts_smooth(X, 120.0, noise_std=-1.0)
    with pytest.raises(InputError, match=r"cutoff`: must be in \(0, fps/2 = 60\) Hz, got 60"):
        temporal.rts_smooth(X, 120.0, cutoff=60.0)
    with pytest.raises(InputError, match="process_std must be a number or a 1-D array"):
        temporal.rts_smooth(X, 120.0, process_std="fast")


@pytest.mark.parametrize(
    ("f", "match"),
    [
        (lambda X: temporal.rts_smooth(X[:5], 120.0), "X`: estimating the noise needs at least 8"),
        (lambda X: temporal.winter_cutoff(X[:5], 120.0), "X`: Winter's .* more than 9 frames"),
        (lambda X: temporal.winter_analysis(X, 120.0, n_grid=2), "n_grid`: must be at least 4"),
        (lambda X: temporal.winter_analysis(X, 120.0, fit_from=0.95), "fit_from`: must be in"),
        (lambda X: temporal.butterworth(X, float("nan"), 6.0), "fps`: must be finite and > 0"),
        (lambda X: temporal.butterworth(X, 120.0, 6.0, order=-1), "order must be a non-negative"),
        (lambda X: temporal.gaussian(X, "2"), "sigma must be a real number"),
    ],
)
def test_the_engines_range_checks_arrive_as_input_errors_naming_the_parameter(f, match):
    with pytest.raises(InputError, match=match):
        f(_signal(50, 2, 0))
