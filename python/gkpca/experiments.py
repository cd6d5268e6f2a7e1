"""The seed's experiments on real (or procedural) motion: Figure 2, Figure 3 and a fraction
sweep, with every setting tuned on training data only.

:func:`run` writes, into an output folder (each file atomically):

- ``figure2.png``: pose-space MSE against pose-space noise for PCA, KPCA and GKPCA (30%) on
  walking and boxing, for the different-trial protocol (train on a clean trial, de-noise a
  noisy different trial of the same subject and activity) and the same-sequence protocol
  (de-noise a noisy copy of the clean training trial);
- ``figure3.png``: top, feature-space noise against pose-space MSE for KPCA and GKPCA (walk);
  bottom, de-noising cost against training-set size (0-600 and beyond) for both;
- ``fraction.png``: GKPCA's error as its fraction grows towards 1 (= KPCA);
- ``results.csv``: every measured number, one row each (long form);
- ``results.md``: the tables, the checks of the seed's claims (cells that miss included),
  the seeds, the machine and the protocol.

Protocol. Noise levels are multiples of the mean per-coordinate standard deviation of the
training poses. Each method is tuned with :func:`gkpca.tuning.tune_levels` on the training
trial alone (held-out contiguous blocks, synthetic noise at the level being tested), then
refitted on the whole training trial and applied once to the test poses. The error is the
seed's ``C = 1/N sum_i |x_i - x^_i|^2``.

Feature-space noise (Figure 3 top): the seed adds "Gaussian white noise in the feature
space" to study errors of a mapping into the de-noiser's feature space (its reference [8]).
Here the noise goes on the coordinates of a clean test pose's projection on the k principal
axes, ``beta -> beta + e`` with ``e ~ N(0, s^2 I_k)`` (the axes are orthonormal, so the
feature-space squared error is ``|e|^2``, measured through the kernel matrix), then the
fixed-point pre-image maps the corrupted projection back to a pose; the x axis is the mean
feature-space squared error, the y axis the mean pose-space squared error.

Examples
--------
>>> import tempfile
>>> from gkpca import experiments
>>> with tempfile.TemporaryDirectory() as d:  # doctest: +SKIP
...     report = experiments.run(d)  # procedural motions, a few minutes
"""

from __future__ import annotations

import csv
import io
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._base import BaseDenoiser, check_array, mean_squared_error, median_distance
from ._estimators import KernelPCADenoiser, PCADenoiser
from ._fsutil import write_atomic
from ._greedy import GreedyKernelPCADenoiser
from ._windows import stack_windows
from .exceptions import InputError
from .tuning import _feature_median, _fit_fold, _fold_capacity, _resolve_k, tune_levels

__all__ = [
    "Config",
    "Trial",
    "Report",
    "QUICK",
    "CMU_FILES",
    "cmu_trials",
    "procedural_trials",
    "feature_noise_preimage",
    "run",
]

#: CMU files used with ``data_dir`` (walking: two trials of subject 35; boxing: one trial of
#: subject 13, cut into disjoint segments).
CMU_FILES = {"walking": ("35_01.bvh", "35_02.bvh"), "boxing": ("13_17.amc", "13.asf")}

#: Columns of ``results.csv``.
CSV_COLUMNS = (
    "experiment",
    "motion",
    "protocol",
    "method",
    "x_name",
    "x",
    "noise_level",
    "noise_std",
    "mse",
    "seconds",
    "seconds_per_pose",
    "n_iter",
    "n_components",
    "sigma",
    "sigma_factor",
    "fraction",
    "n_train",
    "n_basis",
    "n_test",
    "n_values",
    "seed",
)


@dataclass(frozen=True)
class Config:
    """Settings of :func:`run`.

    Attributes
    ----------
    noise_levels : tuple of float
        Pose-space noise standard deviations, as multiples of the mean per-coordinate standard
        deviation of the training poses.
    moderate_level : float
        The level used by the fraction sweep and the cost experiment (one of ``noise_levels``
        is best, so its tuned settings are reused).
    feature_noise : tuple of float
        Target mean feature-space squared errors of Figure 3 (top).
    fractions : tuple of float
        GKPCA fractions of the sweep.
    gkpca_fraction : float
        The seed's GKPCA fraction (30%).
    cost_sizes : tuple of int
        Training-set sizes of the cost experiment (those above the motion's length are
        dropped).
    cost_test_frames : int
        Poses de-noised (single thread) per timing.
    timing_repeats : int
        Timings keep the fastest of this many runs.
    n_splits, gap, max_eval_frames :
        Tuning (see :func:`gkpca.tune`).
    sigma_factors, k_values : tuple or None
        Tuning grid (sigma as multiples of the median pairwise distance); None: the defaults
        of :func:`gkpca.tuning.default_param_grid`.
    max_train_frames : int
        Longer training trials (CMU boxing) are subsampled evenly in time, test segments with
        the same stride, so that at most this many training frames remain.
    procedural_frames : int
        Frames per procedural trial (without ``data_dir``).
    seed : int
        Base seed; every random draw derives from it (the derived seeds are in the outputs).
    """

    noise_levels: tuple[float, ...] = (0.25, 0.5, 1.0, 1.5)
    moderate_level: float = 0.5
    feature_noise: tuple[float, ...] = (0.0, 0.1, 0.2, 0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.6)
    fractions: tuple[float, ...] = (0.05, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0)
    gkpca_fraction: float = 0.3
    cost_sizes: tuple[int, ...] = (25, 50, 100, 200, 300, 400, 500, 600, 900, 1200, 1800, 2400)
    cost_test_frames: int = 200
    timing_repeats: int = 5
    n_splits: int = 3
    gap: int = 0
    max_eval_frames: int | None = 200
    sigma_factors: tuple[float, ...] | None = None
    k_values: tuple[int, ...] | None = None
    max_train_frames: int = 1250
    procedural_frames: int = 600
    seed: int = 0
    issue8: bool = True
    issue8_levels: tuple[float, ...] = (0.25, 0.5, 1.0)
    issue8_max_frames: int = 600
    issue8_sigma_factors: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    issue8_k_values: tuple[int, ...] = (8, 16, 32, 64, 128, 256)
    issue8_windows: tuple[int, ...] = (1, 3, 5, 7, 9)
    issue8_window_sigma_factors: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0, 8.0)
    issue8_kt_neighbors: tuple[int, ...] = (10, 20, 40, 80)
    issue8_alphas: tuple[float, ...] = (1e-4, 1e-2)
    issue8_sklearn_alphas: tuple[float, ...] = (1e-4, 1e-3, 1e-2, 1e-1, 1.0)


#: A small configuration for tests and smoke runs (seconds, not minutes).
QUICK = Config(
    noise_levels=(0.5, 1.0),
    moderate_level=0.5,
    feature_noise=(0.0, 0.2, 0.8),
    fractions=(0.1, 0.3, 1.0),
    cost_sizes=(20, 40, 80, 160),
    cost_test_frames=40,
    timing_repeats=1,
    max_eval_frames=60,
    sigma_factors=(0.5, 1.0, 2.0),
    k_values=(2, 4, 8, 16, 32),
    procedural_frames=300,
    issue8_levels=(0.5, 1.0),
    issue8_max_frames=200,
    issue8_sigma_factors=(1.0, 2.0),
    issue8_k_values=(8, 32),
    issue8_windows=(1, 3),
    issue8_window_sigma_factors=(1.0, 2.0),
    issue8_kt_neighbors=(5, 10),
    issue8_alphas=(1e-3,),
    issue8_sklearn_alphas=(1e-3, 1.0),
)


@dataclass
class Trial:
    """Training and test poses of one activity.

    Attributes
    ----------
    motion : str
        ``"walking"`` or ``"boxing"``.
    train, test : ndarray of shape (n_frames, n_values)
        Clean training poses and clean poses of a different trial (or disjoint segment).
    train_label, test_label : str
        Where they come from.
    cost : ndarray or None
        A long motion for the cost experiment (training sets are its leading frames, test
        poses come from ``cost_test``).
    cost_test : ndarray or None
    """

    motion: str
    train: NDArray[np.float64]
    test: NDArray[np.float64]
    train_label: str
    test_label: str
    cost: NDArray[np.float64] | None = None
    cost_test: NDArray[np.float64] | None = None
    cost_label: str = ""


@dataclass
class Report:
    """What :func:`run` measured and wrote.

    Attributes
    ----------
    rows : list of dict
        Every measured number (the rows of ``results.csv``).
    files : dict of str to Path
        The files written.
    checks : dict
        The seed's claims: for each, the cells checked and the cells that miss.
    elapsed : float
        Wall-clock seconds of the run.
    """

    rows: list[dict[str, Any]]
    files: dict[str, Path]
    checks: dict[str, Any]
    elapsed: float
    config: Config = field(default_factory=Config)


# ------------------------------------------------------------------------------- data
def _stride(n_train: int, max_train_frames: int) -> int:
    return max(1, int(np.ceil(n_train / max_train_frames)))


def cmu_trials(data_dir: str | os.PathLike[str], config: Config = Config()) -> list[Trial]:
    """Walking and boxing trials from CMU files in ``data_dir`` (see :data:`CMU_FILES`).

    Walking: train on 35_01.bvh, test on 35_02.bvh (subject 35, two walk trials). Boxing: the
    only boxing trial, 13_17.amc (4840 frames), is cut in two disjoint contiguous halves:
    train on the first, test on the second; both are subsampled evenly to at most
    ``config.max_train_frames`` training frames (every 2nd frame, 60 fps, by default). The
    cost experiment uses the first half of 13_17 at the full 120 fps.

    Raises
    ------
    InputError
        When a file is missing (the message names it).

    Examples
    --------
    >>> try:
    ...     cmu_trials("/nonexistent")
    ... except InputError as e:
    ...     print(str(e)[:48])
    data_dir /nonexistent lacks the CMU files 35_01.
    """
    from . import mocap

    d = Path(data_dir)
    need = [f for files in CMU_FILES.values() for f in files]
    missing = [f for f in need if not (d / f).is_file()]
    if missing:
        raise InputError(
            f"data_dir {d} lacks the CMU files {', '.join(missing)} (needed: {', '.join(need)})"
        )
    w_train = mocap.load(d / "35_01.bvh").poses
    w_test = mocap.load(d / "35_02.bvh").poses
    box = mocap.load(d / "13_17.amc", skeleton=d / "13.asf").poses
    half = box.shape[0] // 2
    s = _stride(half, config.max_train_frames)
    fps = 120 / s
    return [
        Trial(
            "walking",
            np.ascontiguousarray(w_train),
            np.ascontiguousarray(w_test),
            f"CMU 35_01.bvh ({w_train.shape[0]} frames, 120 fps)",
            f"CMU 35_02.bvh ({w_test.shape[0]} frames)",
        ),
        Trial(
            "boxing",
            np.ascontiguousarray(box[:half:s]),
            np.ascontiguousarray(box[half::s]),
            f"CMU 13_17.amc frames 1-{half} (every {s}: {len(box[:half:s])} frames, {fps:g} fps)",
            f"CMU 13_17.amc frames {half + 1}-{box.shape[0]} (every {s}: "
            f"{len(box[half::s])} frames), a disjoint segment of the only boxing trial",
            cost=np.ascontiguousarray(box[:half]),
            cost_test=np.ascontiguousarray(box[half:]),
            cost_label=f"CMU 13_17.amc frames 1-{half} at 120 fps",
        ),
    ]


def procedural_trials(config: Config = Config()) -> list[Trial]:
    """Procedural walking and boxing: train on seed ``config.seed``, test on the next seed.

    Examples
    --------
    >>> from dataclasses import replace
    >>> t = procedural_trials(replace(QUICK, procedural_frames=20, cost_sizes=(10,)))
    >>> [x.motion for x in t], t[0].train.shape
    (['walking', 'boxing'], (20, 111))
    """
    from .mocap import procedural

    n, s = config.procedural_frames, config.seed
    out = []
    for kind in ("walking", "boxing"):
        train = procedural.generate(kind, n_frames=n, seed=s).poses
        test = procedural.generate(kind, n_frames=n, seed=s + 1).poses
        out.append(
            Trial(
                kind,
                np.ascontiguousarray(train),
                np.ascontiguousarray(test),
                f"procedural {kind}, seed {s} ({n} frames)",
                f"procedural {kind}, seed {s + 1} ({n} frames)",
            )
        )
    n_cost = max(config.cost_sizes)
    cost = procedural.generate("boxing", n_frames=n_cost, seed=s + 2).poses
    out[1].cost = np.ascontiguousarray(cost)
    out[1].cost_test = out[1].test
    out[1].cost_label = f"procedural boxing, seed {s + 2} ({n_cost} frames)"
    return out


# ------------------------------------------------------------------------------- helpers
def _derive(seed: int, *keys: int) -> int:
    """A seed derived from the base seed and a purpose (recorded in the outputs)."""
    return int(np.random.SeedSequence([int(seed), *keys]).generate_state(1, np.uint32)[0])


def _grid(est: Any, X: NDArray[np.float64], config: Config) -> dict[str, list[Any]] | None:
    from .tuning import default_param_grid

    # the seed's per-frame fixed-point grid (the issue-8 table searches windows, pre-images)
    grid = default_param_grid(est, X, config.n_splits, extended=False)
    if config.sigma_factors is None and config.k_values is None:
        return grid
    if config.k_values is not None:
        cap = max(grid["n_components"])
        ks = [k for k in config.k_values if k <= cap]
        grid["n_components"] = ks or [cap]
    if config.sigma_factors is not None and "sigma" in grid:
        med = median_distance(X)
        grid["sigma"] = [f * med for f in config.sigma_factors]
    return grid


def _timed_denoise(
    est: Any, X: NDArray[np.float64], repeats: int, min_time: float = 0.05
) -> tuple[Any, float, float]:
    """De-noise on one thread. A timing repeats the call until ``min_time`` seconds have
    passed (short calls are dominated by jitter on a shared machine) and divides; the fastest
    of ``repeats`` timings is kept. Also returns the mean fixed-point iteration count."""
    params = est.get_params()
    old = params.get("n_jobs")
    if "n_jobs" in params:
        est.set_params(n_jobs=1)
    best, Z = np.inf, None
    try:
        for _ in range(max(1, repeats)):
            count, t0 = 0, time.perf_counter()
            while True:
                Z = est.denoise(X)
                count += 1
                elapsed = time.perf_counter() - t0
                if elapsed >= min_time:
                    break
            best = min(best, elapsed / count)
    finally:
        if "n_jobs" in params:
            est.set_params(n_jobs=old)
    info = getattr(est, "denoise_info_", None)
    iters = float(np.mean(info.n_iter)) if info is not None else float("nan")
    return Z, best, iters


def _timed_result(
    est: Any, noisy: NDArray[np.float64], clean: NDArray[np.float64], repeats: int
) -> dict[str, Any]:
    """The de-noising columns of a result row: error against ``clean`` and the
    :func:`_timed_denoise` timing of ``est`` on ``noisy``."""
    Z, sec, iters = _timed_denoise(est, noisy, repeats)
    return {
        "mse": mean_squared_error(clean, Z),
        "seconds": sec,
        "seconds_per_pose": sec / clean.shape[0],
        "n_iter": iters,
    }


def _describe(est: Any, X: NDArray[np.float64]) -> dict[str, Any]:
    med = median_distance(X)
    sigma = getattr(est, "sigma_", None)
    basis = getattr(est, "basis_indices_", None)
    return {
        "n_components": int(est.n_components_),
        "sigma": "" if sigma is None else float(sigma),
        "sigma_factor": "" if sigma is None else float(sigma) / med,
        "fraction": getattr(est, "fraction", "") if basis is not None else "",
        "n_train": int(X.shape[0]),
        "n_basis": int(len(basis)) if basis is not None else "",
    }


class _Log:
    def __init__(self, enabled: bool, stream: Any = None) -> None:
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()

    def __call__(self, msg: str) -> None:
        if self.enabled:
            self.stream.write(f"[{time.perf_counter() - self.t0:6.1f} s] {msg}\n")
            self.stream.flush()

    def bar(self, label: str) -> Callable[[int, int], None]:
        last = [-1]

        def report(done: int, total: int) -> None:
            step = max(1, total // 4)
            if self.enabled and (done == total or done // step != last[0]):
                last[0] = done // step
                self(f"  {label}: {done}/{total} fits")

        return report


# ------------------------------------------------------------------------------- pre-image
def _expansion_axes(est: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``c`` and ``A`` with ``gamma(x) = c + beta(x) A^T`` (the projection's expansion over the
    model's basis images, affine in the principal coordinates ``beta``)."""
    if isinstance(est, GreedyKernelPCADenoiser):
        return np.asarray(est.mean_coef_, dtype=float), np.asarray(est.alphas_, dtype=float)
    n = est.X_fit_.shape[0]
    a = np.asarray(est.alphas_, dtype=float)
    return np.full(n, 1.0 / n), a - a.sum(axis=0) / n


def _gauss(A: NDArray[np.float64], B: NDArray[np.float64], sigma: float) -> NDArray[np.float64]:
    d2 = (A * A).sum(1)[:, None] + (B * B).sum(1)[None, :] - 2.0 * (A @ B.T)
    return np.exp(-np.maximum(d2, 0.0) / (2.0 * sigma * sigma))


def feature_noise_preimage(
    est: KernelPCADenoiser, X: NDArray[np.float64], feature_mse: float, seed: int
) -> tuple[NDArray[np.float64], float]:
    """Corrupt the feature-space projections of clean poses ``X`` and map them back to poses.

    The principal coordinates ``beta`` of each pose get Gaussian noise ``e ~ N(0, s^2 I_k)``
    with ``k s^2 = feature_mse`` (the expected feature-space squared error, as the axes are
    orthonormal); the corrupted projection ``P Phi(x) + sum_j e_j V_j`` is mapped back to pose
    space by the fixed-point iteration started at ``x`` (the estimator's ``max_iter`` and
    tolerance; a collapsed denominator restarts once from the nearest basis pose).

    Parameters
    ----------
    est : KernelPCADenoiser or GreedyKernelPCADenoiser, fitted, Gaussian kernel
    X : ndarray of shape (n_poses, n_features)
    feature_mse : float
        Target mean of ``|e|^2``.
    seed : int

    Returns
    -------
    Z : ndarray of the shape of X
        The pre-images.
    measured : float
        The mean feature-space squared error actually added, ``dgamma^T K dgamma``.

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca import KernelPCADenoiser
    >>> t = np.linspace(0, 2 * np.pi, 80)
    >>> X = np.c_[np.cos(t), np.sin(t)]
    >>> est = KernelPCADenoiser(n_components=6, sigma=0.7).fit(X)
    >>> Z, m = feature_noise_preimage(est, X[:10], 0.0, seed=0)
    >>> bool(np.allclose(Z, est.denoise(X[:10]), atol=1e-5)), m
    (True, 0.0)
    """
    if est.kernel_params_["kernel"] not in ("gaussian", "rbf"):
        raise InputError("feature_noise_preimage needs a Gaussian-kernel model")
    B = np.asarray(est.X_fit_, dtype=float)
    sigma = float(est.sigma_)
    c, Ax = _expansion_axes(est)
    beta = est.transform(X)
    gamma = c + beta @ Ax.T
    ref = est.expansion(X)
    if not np.allclose(gamma, ref, rtol=1e-6, atol=1e-9 * max(1.0, float(np.abs(ref).max()))):
        raise RuntimeError("the model's expansion is not c + beta A^T; update _expansion_axes")
    k = Ax.shape[1]
    rng = np.random.default_rng(seed)
    e = rng.normal(0.0, np.sqrt(feature_mse / k), size=beta.shape) if feature_mse > 0 else None
    if e is not None:
        dg = e @ Ax.T
        K = _gauss(B, B, sigma)
        measured = float(np.mean(np.einsum("ij,jk,ik->i", dg, K, dg)))
        gamma = gamma + dg
    else:
        measured = 0.0
    tol = float(getattr(est, "preimage_tol", getattr(est, "tol", 1e-7)) or 0.0)
    scale = float(np.sqrt(np.mean(np.sum((B - B.mean(0)) ** 2, axis=1))))
    Z = _fixed_point(B, gamma, np.array(X, dtype=float), sigma, int(est.max_iter), tol * scale)
    return Z, measured


def _fixed_point(
    B: NDArray[np.float64],
    gamma: NDArray[np.float64],
    Z: NDArray[np.float64],
    sigma: float,
    max_iter: int,
    tol: float,
) -> NDArray[np.float64]:
    """``z <- sum_i g_i k(z, b_i) b_i / sum_i g_i k(z, b_i)`` for every row, vectorised."""
    X0 = Z.copy()
    active = np.arange(Z.shape[0])
    restarted = np.zeros(Z.shape[0], dtype=bool)
    for _ in range(max_iter):
        if active.size == 0:
            break
        K = _gauss(Z[active], B, sigma)
        W = gamma[active] * K
        den = W.sum(axis=1)
        collapsed = np.abs(den) < 1e-10 * np.abs(W).sum(axis=1)
        new = (W @ B) / np.where(collapsed, 1.0, den)[:, None]
        give_up = np.zeros(active.size, dtype=bool)
        if collapsed.any():
            where = np.flatnonzero(collapsed)
            rows = active[where]
            fresh = ~restarted[rows]
            if fresh.any():  # restart once from the basis pose nearest to the input
                near = np.argmax(_gauss(X0[rows[fresh]], B, sigma), axis=1)
                Z[rows[fresh]] = B[near]
                restarted[rows[fresh]] = True
            new[where] = Z[rows]
            give_up[where[~fresh]] = True
        step = np.sqrt(np.sum((new - Z[active]) ** 2, axis=1))
        Z[active] = new
        done = ((step <= tol) & ~collapsed) | give_up
        active = active[~done]
    return Z


# ------------------------------------------------------------------------------- experiments
def _tune_all(
    trial: Trial, config: Config, log: _Log, mi: int
) -> tuple[dict[str, list[Any]], list[float], float]:
    """Tune PCA, KPCA and GKPCA at every noise level on the training trial alone."""
    X = trial.train
    sd = float(X.std(axis=0).mean())
    stds = [lv * sd for lv in config.noise_levels]
    tuned: dict[str, list[Any]] = {}
    makers = {
        "PCA": PCADenoiser(),
        "KPCA": KernelPCADenoiser(),
        "GKPCA": GreedyKernelPCADenoiser(fraction=config.gkpca_fraction, random_state=0),
    }
    for j, (name, est) in enumerate(makers.items()):
        t0 = time.perf_counter()
        log(
            f"{trial.motion}: tuning {name} on {X.shape[0]} training frames, "
            f"{len(stds)} noise levels"
        )
        tuned[name] = tune_levels(
            est,
            X,
            stds,
            _grid(est, X, config),
            config.n_splits,
            _derive(config.seed, mi, 1, j),
            gap=config.gap,
            max_eval_frames=config.max_eval_frames,
            progress=log.bar(f"{trial.motion} {name}"),
        )
        log(f"{trial.motion}: {name} tuned in {time.perf_counter() - t0:.1f} s")
    return tuned, stds, sd


def _figure2(
    trial: Trial, tuned: dict[str, list[Any]], stds: list[float], config: Config, mi: int
) -> list[dict[str, Any]]:
    rows = []
    d = trial.train.shape[1]
    for proto, P, pi in (("different-trial", trial.test, 0), ("same-sequence", trial.train, 1)):
        for li, (level, std) in enumerate(zip(config.noise_levels, stds, strict=True)):
            seed = _derive(config.seed, mi, 2, pi, li)
            noisy = P + np.random.default_rng(seed).normal(0.0, std, P.shape)
            base = {
                "experiment": "figure2",
                "motion": trial.motion,
                "protocol": proto,
                "x_name": "noise_level",
                "x": level,
                "noise_level": level,
                "noise_std": std,
                "n_test": P.shape[0],
                "n_values": d,
                "seed": seed,
            }
            rows.append({**base, "method": "noisy", "mse": mean_squared_error(P, noisy)})
            for name, models in tuned.items():
                est = models[li]
                rows.append(
                    {
                        **base,
                        **_describe(est, trial.train),
                        "method": name,
                        **_timed_result(est, noisy, P, config.timing_repeats),
                    }
                )
    return rows


def _figure3_feature(
    trial: Trial, tuned: dict[str, list[Any]], config: Config, li: int, mi: int
) -> tuple[list[dict[str, Any]], float]:
    rows, worst = [], 0.0
    for name in ("KPCA", "GKPCA"):
        est = tuned[name][li]
        plain = est.denoise(trial.test)
        for fi, f in enumerate(config.feature_noise):
            seed = _derive(config.seed, mi, 3, fi)
            Z, measured = feature_noise_preimage(est, trial.test, f, seed)
            if f == 0:
                worst = max(worst, float(np.max(np.abs(Z - plain))))
            rows.append(
                {
                    "experiment": "figure3_feature",
                    "motion": trial.motion,
                    "protocol": "different-trial, clean poses",
                    "method": name,
                    "x_name": "feature_mse",
                    "x": measured,
                    "noise_level": f,
                    "noise_std": np.sqrt(f / est.n_components_),
                    "mse": mean_squared_error(trial.test, Z),
                    "n_test": trial.test.shape[0],
                    "n_values": trial.test.shape[1],
                    "seed": seed,
                    **_describe(est, trial.train),
                }
            )
    return rows, worst


def _figure3_cost(
    trial: Trial, tuned: dict[str, list[Any]], config: Config, li: int, mi: int, log: _Log
) -> list[dict[str, Any]]:
    assert trial.cost is not None and trial.cost_test is not None
    C = trial.cost
    kp = tuned["KPCA"][li]
    sigma, k = float(kp.sigma_), int(kp.n_components_)
    sd = float(C.std(axis=0).mean())
    std = config.moderate_level * sd
    pick = np.linspace(0, trial.cost_test.shape[0] - 1, config.cost_test_frames).round()
    T = trial.cost_test[np.unique(pick.astype(np.int64))]
    seed = _derive(config.seed, mi, 4)
    noisy = T + np.random.default_rng(seed).normal(0.0, std, T.shape)
    rows = []
    sizes = [n for n in config.cost_sizes if n <= C.shape[0]]
    for n in sizes:
        X = C[:n]
        for name in ("KPCA", "GKPCA"):
            t0 = time.perf_counter()
            if name == "KPCA":
                est: Any = KernelPCADenoiser(n_components=min(k, n), sigma=sigma).fit(X)
            else:
                m = max(1, int(np.floor(config.gkpca_fraction * n + 0.5)))
                est = _fit_fold(
                    GreedyKernelPCADenoiser(sigma=sigma, fraction=config.gkpca_fraction),
                    {},
                    X,
                    min(k, m),
                )
            fit_s = time.perf_counter() - t0
            rows.append(
                {
                    "experiment": "figure3_cost",
                    "motion": trial.motion,
                    "protocol": "cost",
                    "method": name,
                    "x_name": "n_train",
                    "x": n,
                    "noise_level": config.moderate_level,
                    "noise_std": std,
                    **_timed_result(est, noisy, T, config.timing_repeats),
                    "n_test": T.shape[0],
                    "n_values": T.shape[1],
                    "seed": seed,
                    **_describe(est, X),
                    "fit_seconds": fit_s,
                }
            )
        log(f"cost: N = {n} done")
    return rows


def _fraction_sweep(
    trial: Trial, tuned: dict[str, list[Any]], stds: list[float], config: Config, li: int, mi: int
) -> list[dict[str, Any]]:
    kp = tuned["KPCA"][li]
    sigma, k = float(kp.sigma_), int(kp.n_components_)
    seed = _derive(config.seed, mi, 5)
    P = trial.test
    noisy = P + np.random.default_rng(seed).normal(0.0, stds[li], P.shape)
    base = {
        "experiment": "fraction",
        "motion": trial.motion,
        "protocol": "different-trial",
        "noise_level": config.noise_levels[li],
        "noise_std": stds[li],
        "n_test": P.shape[0],
        "n_values": P.shape[1],
        "seed": seed,
        "x_name": "fraction",
    }
    rows = [
        {
            **base,
            **_describe(kp, trial.train),
            "method": "KPCA",
            "x": 1.0,
            **_timed_result(kp, noisy, P, config.timing_repeats),
        }
    ]
    n = trial.train.shape[0]
    for f in config.fractions:
        m = max(1, int(np.floor(f * n + 0.5)))
        est = _fit_fold(
            GreedyKernelPCADenoiser(sigma=sigma, fraction=f), {}, trial.train, min(k, m)
        )
        rows.append(
            {
                **base,
                **_describe(est, trial.train),
                "method": "GKPCA",
                "x": f,
                **_timed_result(est, noisy, P, config.timing_repeats),
            }
        )
    return rows


# ------------------------------------------------------------------------------- issue 8
class _SklearnKPCA(BaseDenoiser):
    """scikit-learn's KernelPCA (rbf, ``fit_inverse_transform=True``) as a de-noiser, so that
    :func:`gkpca.tune` tunes it with exactly gkpca's protocol (folds, noise draws)."""

    def __init__(self, n_components: int | None = None, gamma: float = 1.0, alpha: float = 1.0):
        self.n_components = n_components
        self.gamma = gamma
        self.alpha = alpha

    def fit(self, X: Any, y: object = None) -> _SklearnKPCA:
        from sklearn.decomposition import KernelPCA

        A = check_array(X)
        k = min(int(self.n_components or 8), A.shape[0])
        self.model_ = KernelPCA(
            n_components=k,
            kernel="rbf",
            gamma=float(self.gamma),
            alpha=float(self.alpha),
            fit_inverse_transform=True,
            eigen_solver="dense",
        ).fit(A)
        self.n_components_ = k
        self.n_features_in_ = A.shape[1]
        return self

    def denoise(self, X: Any) -> NDArray[np.float64]:
        A = check_array(X)
        return np.asarray(self.model_.inverse_transform(self.model_.transform(A)))


def _issue8_grids(X: NDArray[np.float64], config: Config) -> dict[str, tuple[Any, list[Any]]]:
    """The estimators and grids (lists of dicts, one per window and pre-image) of the table."""
    ks = list(config.issue8_k_values)
    out: dict[str, tuple[Any, list[Any]]] = {}
    out["PCA"] = (
        PCADenoiser(),
        [{"window": [w], "n_components": ks} for w in config.issue8_windows],
    )
    for name, est in (
        ("KPCA", KernelPCADenoiser()),
        ("GKPCA", GreedyKernelPCADenoiser(fraction=config.gkpca_fraction, random_state=0)),
    ):
        grids: list[Any] = []
        for w in config.issue8_windows:
            med = median_distance(stack_windows(X, w))
            sig = [f * med for f in config.issue8_sigma_factors]
            # windows are far apart relative to frames: their fixed point gets wider kernels
            wsig = sig if w == 1 else [f * med for f in config.issue8_window_sigma_factors]
            grids.append(
                {"window": [w], "preimage": ["fixed-point"], "sigma": wsig, "n_components": ks}
            )
            if name == "KPCA" and w == 1:
                grids.append(
                    {
                        "window": [w],
                        "preimage": ["kwok-tsang"],
                        "n_neighbors": list(config.issue8_kt_neighbors),
                        "sigma": sig,
                        "n_components": ks,
                    }
                )
            for sg in sig:
                fm = _feature_median(sg, med)
                grids.append(
                    {
                        "window": [w],
                        "preimage": ["learned"],
                        "sigma": [sg],
                        "preimage_sigma": [fm, 2.0 * fm],
                        "preimage_alpha": list(config.issue8_alphas),
                        "n_components": ks,
                    }
                )
        out[name] = (est, grids)
    return out


def _issue8_variants(name: str) -> list[tuple[str, Callable[[dict[str, Any]], bool]]]:
    """Rows of the table drawn from one search: (label, which candidates)."""
    w1 = lambda p: p.get("window", 1) == 1  # noqa: E731
    if name == "PCA":
        return [("PCA", w1), ("PCA windowed", lambda p: not w1(p))]
    out = [
        (f"{name} {pre}", lambda p, pre=pre: w1(p) and p.get("preimage") == pre)
        for pre in (
            ("fixed-point", "learned", "kwok-tsang")
            if name == "KPCA"
            else ("fixed-point", "learned")
        )
    ]
    return out + [(f"{name} windowed", lambda p: not w1(p))]


def _issue8(trial: Trial, config: Config, log: _Log, mi: int) -> tuple[list[dict[str, Any]], str]:
    """Pre-images, windows and scikit-learn's tuned KernelPCA at ``config.issue8_levels``;
    every method tuned on the (subsampled) training trial only, the same folds and noise."""
    s = _stride(trial.train.shape[0], config.issue8_max_frames)
    X = np.ascontiguousarray(trial.train[::s])
    T = np.ascontiguousarray(trial.test[::s][: config.issue8_max_frames])
    sd = float(X.std(axis=0).mean())
    stds = [lv * sd for lv in config.issue8_levels]
    seed = _derive(config.seed, mi, 8)
    kw = dict(gap=config.gap, max_eval_frames=None, refit=False)
    searches = _issue8_grids(X, config)
    note = ""
    try:
        import sklearn  # noqa: F401

        meds = median_distance(X)
        gammas = [1.0 / (2.0 * (f * meds) ** 2) for f in config.issue8_sigma_factors]
        searches["scikit-learn KernelPCA"] = (
            _SklearnKPCA(),
            [
                {
                    "gamma": gammas,
                    "alpha": list(config.issue8_sklearn_alphas),
                    "n_components": list(config.issue8_k_values),
                }
            ],
        )
    except ImportError:
        note = "scikit-learn is not installed: its KernelPCA rows are skipped."
    found: dict[str, list[tuple[dict[str, Any], dict[str, Any]]]] = {}
    fit_s: dict[str, float] = {}
    for name, (est, grid) in searches.items():
        t0 = time.perf_counter()
        found[name] = tune_levels(
            est,
            X,
            stds,
            grid,
            config.n_splits,
            seed,
            progress=log.bar(f"{trial.motion} {name}"),
            **kw,
        )
        fit_s[name] = time.perf_counter() - t0
        log(f"{trial.motion}: issue 8 {name} tuned in {fit_s[name]:.1f} s")
    rows: list[dict[str, Any]] = []
    for li, (level, std) in enumerate(zip(config.issue8_levels, stds, strict=True)):
        rs = _derive(config.seed, mi, 9, li)
        noisy = T + np.random.default_rng(rs).normal(0.0, std, T.shape)
        base = {
            "experiment": "issue8",
            "motion": trial.motion,
            "protocol": "different-trial",
            "x_name": "noise_level",
            "x": level,
            "noise_level": level,
            "noise_std": std,
            "n_train": X.shape[0],
            "n_test": T.shape[0],
            "n_values": X.shape[1],
            "seed": rs,
        }
        rows.append({**base, "method": "noisy", "mse": mean_squared_error(T, noisy)})
        picks: list[tuple[float, str, dict[str, Any]]] = []
        for name, per_level in found.items():
            est = searches[name][0]
            _, res = per_level[li]
            params, scores = res["params"], np.asarray(res["mean_test_score"])
            variants = (
                [("scikit-learn KernelPCA", lambda p: True)]
                if name.startswith("scikit")
                else _issue8_variants(name)
            )
            for label, which in variants:
                idx = [i for i, p in enumerate(params) if which(p)]
                if not idx:
                    continue
                i = max(idx, key=lambda j: scores[j])
                if not name.startswith("scikit"):
                    picks.append((float(scores[i]), name, params[i]))
                rows.append(
                    {
                        **base,
                        **_issue8_row(est, params[i], X, T, noisy),
                        "method": label,
                        "cv_mse": -float(scores[i]),
                    }
                )
        # the tuner's pick: the best cross-validated candidate of every gkpca search
        score, name, p = max(picks, key=lambda t: t[0])
        row = _issue8_row(searches[name][0], p, X, T, noisy)
        rows.append(
            {
                **base,
                **row,
                "method": "gkpca tuned",
                "cv_mse": -score,
                "picked": f"{name} {_params_text(p)}",
            }
        )
    return rows, note


def _params_text(p: dict[str, Any]) -> str:
    return ", ".join(
        f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in sorted(p.items())
    )


def _issue8_row(
    est: Any,
    params: dict[str, Any],
    X: NDArray[np.float64],
    T: NDArray[np.float64],
    noisy: NDArray[np.float64],
) -> dict[str, Any]:
    """Refit one candidate on the whole training trial and de-noise the test trial."""
    from .tuning import _clone

    t0 = time.perf_counter()
    rest = {k: v for k, v in params.items() if k != "n_components"}
    probe = _clone(est, **rest)
    k = _resolve_k(params.get("n_components"), _fold_capacity(probe, X.shape[0], X.shape[1]))
    if isinstance(est, _SklearnKPCA):
        model = probe.set_params(n_components=k).fit(X)
    else:
        model = _fit_fold(est, rest, X, k)
    fit = time.perf_counter() - t0
    t0 = time.perf_counter()
    Z = model.denoise(noisy)
    sec = time.perf_counter() - t0
    out = {
        "mse": mean_squared_error(T, Z),
        "seconds": sec,
        "fit_seconds": fit,
        "n_components": int(getattr(model, "n_components_", k)),
        "params": _params_text(params),
    }
    if "sigma" in params:
        out["sigma"] = params["sigma"]
    if isinstance(model, GreedyKernelPCADenoiser):
        out["n_basis"] = int(len(model.basis_indices_))
    return out


# ------------------------------------------------------------------------------- checks
def _checks(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The seed's claims, cell by cell (a cell: motion, protocol, noise level)."""
    cells: dict[tuple[str, str, float], dict[str, dict[str, Any]]] = {}
    for r in rows:
        if r["experiment"] == "figure2":
            cells.setdefault((r["motion"], r["protocol"], r["noise_level"]), {})[r["method"]] = r
    out: dict[str, Any] = {}
    claims = {
        "KPCA below PCA": lambda c: c["KPCA"]["mse"] < c["PCA"]["mse"],
        "GKPCA below PCA": lambda c: c["GKPCA"]["mse"] < c["PCA"]["mse"],
        "GKPCA within 5% of KPCA": lambda c: c["GKPCA"]["mse"] <= 1.05 * c["KPCA"]["mse"],
        "GKPCA de-noising time <= 0.35 x KPCA's": lambda c: (
            c["GKPCA"]["seconds"] <= 0.35 * c["KPCA"]["seconds"]
        ),
    }
    for name, test in claims.items():
        misses = [f"{m} {p} {lv:g}" for (m, p, lv), c in sorted(cells.items()) if not test(c)]
        out[name] = {"cells": len(cells), "misses": misses}
    cost = [r for r in rows if r["experiment"] == "figure3_cost"]
    for name in ("KPCA", "GKPCA"):
        pts = sorted((r["x"], r["seconds_per_pose"]) for r in cost if r["method"] == name)
        if len(pts) >= 3:
            x, y = np.array(pts).T
            b, a = np.polyfit(x, y, 1)
            r2 = 1.0 - np.sum((y - (a + b * x)) ** 2) / max(np.sum((y - y.mean()) ** 2), 1e-300)
            out[f"{name} cost linear in N"] = {"slope": b, "intercept": a, "r2": r2}
    return out


# ------------------------------------------------------------------------------- output
def _save_figure(fig: Any, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    write_atomic(path, buf.getvalue())


def _fmt(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        return "" if not np.isfinite(v) else f"{float(v):.6g}"
    return str(v)


def _csv(rows: list[dict[str, Any]]) -> bytes:
    buf = io.StringIO()
    cols = list(CSV_COLUMNS) + ["fit_seconds", "cv_mse", "params"]
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: _fmt(r.get(c, "")) for c in cols})
    return buf.getvalue().encode()


def _plots(rows: list[dict[str, Any]], out: Path, motions: list[str]) -> dict[str, Path]:
    from .viz import _pyplot

    plt = _pyplot()
    colours = {"noisy": "0.6", "PCA": "tab:orange", "KPCA": "tab:blue", "GKPCA": "tab:red"}
    styles = {"noisy": "--", "PCA": "o-", "KPCA": "s-", "GKPCA": "^--"}
    files = {}
    # Figure 2
    fig, axes = plt.subplots(len(motions), 2, figsize=(10, 3.6 * len(motions)), squeeze=False)
    for i, m in enumerate(motions):
        for j, proto in enumerate(("different-trial", "same-sequence")):
            ax = axes[i][j]
            for meth in ("noisy", "PCA", "KPCA", "GKPCA"):
                pts = sorted(
                    (r["x"], r["mse"])
                    for r in rows
                    if r["experiment"] == "figure2"
                    and r["motion"] == m
                    and r["protocol"] == proto
                    and r["method"] == meth
                )
                if pts:
                    x, y = np.array(pts).T
                    label = "GKPCA (30%)" if meth == "GKPCA" else meth
                    ax.plot(x, y, styles[meth], color=colours[meth], label=label, ms=5)
            ax.set_title(f"{m}, {proto}")
            ax.set_yscale("log")
            ax.set_xlabel("pose-space noise std (x mean coordinate sd)")
            ax.set_ylabel("mse - pose space (log scale)")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=8)
    fig.tight_layout()
    files["figure2"] = out / "figure2.png"
    _save_figure(fig, files["figure2"])
    plt.close(fig)
    # Figure 3
    fig = plt.figure(figsize=(10, 8))
    ax = fig.add_subplot(2, 1, 1)
    for meth in ("KPCA", "GKPCA"):
        pts = sorted(
            (r["x"], r["mse"])
            for r in rows
            if r["experiment"] == "figure3_feature" and r["method"] == meth
        )
        if pts:
            x, y = np.array(pts).T
            ax.plot(x, y, styles[meth], color=colours[meth], label=meth)
    ax.set_xlabel("mse - feature space")
    ax.set_ylabel("mse - pose space")
    ax.set_title("feature-space noise vs pose-space error (walking, test trial)")
    ax.grid(alpha=0.3)
    ax.legend()
    cost = [r for r in rows if r["experiment"] == "figure3_cost"]
    for j, lim in enumerate((600, None)):
        ax = fig.add_subplot(2, 2, 3 + j)
        for meth in ("KPCA", "GKPCA"):
            pts = sorted(
                (r["x"], 1e3 * r["seconds_per_pose"])
                for r in cost
                if r["method"] == meth and (lim is None or r["x"] <= lim)
            )
            if pts:
                x, y = np.array(pts).T
                ax.plot(
                    x,
                    y,
                    "o-",
                    color=colours[meth],
                    label="GKPCA (30% basis)" if meth == "GKPCA" else meth,
                )
        ax.set_xlabel("size of training set")
        ax.set_ylabel("de-noising cost (ms per pose, 1 thread)")
        ax.set_title("training sizes 0-600" if lim else "all training sizes")
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    files["figure3"] = out / "figure3.png"
    _save_figure(fig, files["figure3"])
    plt.close(fig)
    # fraction sweep
    fig, axes = plt.subplots(1, len(motions), figsize=(5 * len(motions), 3.6), squeeze=False)
    for i, m in enumerate(motions):
        ax = axes[0][i]
        fr = [r for r in rows if r["experiment"] == "fraction" and r["motion"] == m]
        pts = sorted((r["x"], r["mse"]) for r in fr if r["method"] == "GKPCA")
        if pts:
            x, y = np.array(pts).T
            ax.plot(x, y, "o-", color=colours["GKPCA"], label="GKPCA")
        for r in fr:
            if r["method"] == "KPCA":
                ax.axhline(r["mse"], color=colours["KPCA"], ls="--", label="KPCA (all frames)")
        ax.set_xlabel("GKPCA fraction of the training frames")
        ax.set_ylabel("mse - pose space")
        ax.set_title(f"{m}: GKPCA tends to KPCA")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    files["fraction"] = out / "fraction.png"
    _save_figure(fig, files["fraction"])
    plt.close(fig)
    return files


def _md_table(header: Sequence[str], body: Sequence[Sequence[Any]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in body]
    return lines


def _f(v: Any, nd: int = 4) -> str:
    return "" if v == "" or v is None else f"{float(v):.{nd}g}"


def _markdown(
    rows: list[dict[str, Any]],
    checks: dict[str, Any],
    trials: list[Trial],
    config: Config,
    source: str,
    elapsed: float,
    extra: dict[str, Any],
) -> bytes:
    from . import __version__

    L: list[str] = ["# gkpca reproduce: the seed's experiments", ""]
    L += [
        f"- gkpca {__version__}, Python {platform.python_version()}, NumPy {np.__version__}",
        f"- machine: {platform.machine()}, {platform.processor() or platform.platform()}, "
        f"{os.cpu_count()} logical CPUs ({platform.platform()})",
        f"- data: {source}",
        f"- base seed {config.seed} (derived seeds per row in results.csv), "
        f"run time {elapsed:.0f} s",
        "",
        "Protocol: every method is tuned on its training trial only (held-out contiguous "
        f"blocks, {config.n_splits} splits, synthetic noise at the tested level), then refitted "
        "on the whole training trial and applied once. Noise std = level x the mean "
        "per-coordinate sd of the training poses. MSE is C = 1/N sum_i |x_i - x^_i|^2 "
        "(squared pose-vector error per frame). Times: single-thread de-noising, fastest "
        f"of {config.timing_repeats}.",
        "",
    ]
    for t in trials:
        L.append(
            f"- {t.motion}: train {t.train_label}; test {t.test_label}"
            + (f"; cost: {t.cost_label}" if t.cost_label else "")
        )
    L += ["", "## Figure 2: pose-space MSE", ""]
    cells: dict[tuple[str, str, float], dict[str, dict[str, Any]]] = {}
    for r in rows:
        if r["experiment"] == "figure2":
            cells.setdefault((r["motion"], r["protocol"], r["noise_level"]), {})[r["method"]] = r
    body = []
    for (m, p, lv), c in cells.items():
        ratio = c["GKPCA"]["mse"] / c["KPCA"]["mse"]
        tr = c["GKPCA"]["seconds"] / c["KPCA"]["seconds"]
        miss = []
        if not c["KPCA"]["mse"] < c["PCA"]["mse"]:
            miss.append("KPCA>=PCA")
        if not c["GKPCA"]["mse"] < c["PCA"]["mse"]:
            miss.append("GKPCA>=PCA")
        if ratio > 1.05:
            miss.append("GKPCA>1.05 KPCA")
        if tr > 0.35:
            miss.append("time>0.35")
        body.append(
            [
                m,
                p,
                f"{lv:g}",
                _f(c["noisy"]["noise_std"]),
                _f(c["noisy"]["mse"]),
                _f(c["PCA"]["mse"]),
                _f(c["KPCA"]["mse"]),
                _f(c["GKPCA"]["mse"]),
                f"{ratio:.3f}",
                f"{tr:.2f}",
                "ok" if not miss else "MISS: " + ", ".join(miss),
            ]
        )
    L += _md_table(
        [
            "motion",
            "protocol",
            "level",
            "noise std",
            "noisy",
            "PCA",
            "KPCA",
            "GKPCA 30%",
            "GKPCA/KPCA",
            "time GKPCA/KPCA",
            "checks",
        ],
        body,
    )
    L += [
        "",
        "Tuned settings (training data only; sigma as a multiple of the median pairwise "
        "distance of the training poses):",
        "",
    ]
    body = []
    seen = set()
    for r in rows:
        if r["experiment"] != "figure2" or r["protocol"] != "different-trial":
            continue
        key = (r["motion"], r["noise_level"])
        if key in seen:
            continue
        seen.add(key)
        c = cells[(r["motion"], r["protocol"], r["noise_level"])]
        body.append(
            [
                r["motion"],
                f"{r['noise_level']:g}",
                c["PCA"]["n_components"],
                f"{c['KPCA']['n_components']} / {_f(c['KPCA']['sigma_factor'], 3)}",
                f"{c['GKPCA']['n_components']} / {_f(c['GKPCA']['sigma_factor'], 3)}"
                f" (M = {c['GKPCA']['n_basis']})",
            ]
        )
    L += _md_table(["motion", "level", "PCA k", "KPCA k / sigma", "GKPCA k / sigma"], body)
    L += ["", "## The seed's claims, checked", ""]
    for name, v in checks.items():
        if "misses" in v:
            n_ok = v["cells"] - len(v["misses"])
            L.append(
                f"- {name}: {n_ok}/{v['cells']} cells"
                + (f"; misses: {', '.join(v['misses'])}" if v["misses"] else "")
            )
        else:
            L.append(
                f"- {name}: slope {v['slope'] * 1e6:.4g} us per pose per training frame, "
                f"intercept {v['intercept'] * 1e3:.3g} ms, R^2 = {v['r2']:.4f}"
            )
    L += ["", "## Figure 3 (top): feature-space noise (walking)", ""]
    fe = [r for r in rows if r["experiment"] == "figure3_feature"]
    levels = sorted({r["noise_level"] for r in fe})
    by = {(r["method"], r["noise_level"]): r for r in fe}
    body = []
    for f in levels:
        k, g = by.get(("KPCA", f)), by.get(("GKPCA", f))
        body.append(
            [
                f"{f:g}",
                _f(k["x"]) if k else "",
                _f(k["mse"]) if k else "",
                _f(g["x"]) if g else "",
                _f(g["mse"]) if g else "",
            ]
        )
    L += _md_table(
        [
            "target feature mse",
            "KPCA feature mse",
            "KPCA pose mse",
            "GKPCA feature mse",
            "GKPCA pose mse",
        ],
        body,
    )
    L += [
        "",
        f"Self-check: with no feature noise the NumPy fixed point used here matches "
        f"gkpca's de-noiser to {extra.get('preimage_check', float('nan')):.2g} (max abs).",
        "",
    ]
    L += ["## Figure 3 (bottom): de-noising cost vs training-set size", ""]
    co = [r for r in rows if r["experiment"] == "figure3_cost"]
    byc = {(r["method"], r["x"]): r for r in co}
    body = []
    for n in sorted({r["x"] for r in co}):
        k, g = byc.get(("KPCA", n)), byc.get(("GKPCA", n))
        body.append(
            [
                n,
                _f(1e3 * k["seconds_per_pose"]) if k else "",
                _f(k["n_iter"], 3) if k else "",
                g["n_basis"] if g else "",
                _f(1e3 * g["seconds_per_pose"]) if g else "",
                _f(g["n_iter"], 3) if g else "",
                f"{g['seconds'] / k['seconds']:.2f}" if k and g else "",
            ]
        )
    L += _md_table(
        [
            "N",
            "KPCA ms/pose",
            "KPCA iters",
            "GKPCA M",
            "GKPCA ms/pose",
            "GKPCA iters",
            "GKPCA/KPCA",
        ],
        body,
    )
    L += ["", "## Fraction sweep (different trial, moderate noise)", ""]
    fr = [r for r in rows if r["experiment"] == "fraction"]
    body = []
    for r in fr:
        kp = next(x for x in fr if x["motion"] == r["motion"] and x["method"] == "KPCA")
        body.append(
            [
                r["motion"],
                r["method"],
                _f(r["x"], 3),
                r["n_basis"] or r["n_train"],
                r["n_components"],
                _f(r["mse"]),
                f"{r['mse'] / kp['mse']:.3f}",
                f"{r['seconds'] / kp['seconds']:.2f}",
            ]
        )
    L += _md_table(
        ["motion", "method", "fraction", "M", "k", "mse", "mse / KPCA", "time / KPCA"], body
    )
    L += ["", "Sigma and k are KPCA's tuned values (k capped at M) for every fraction.", ""]
    L += _issue8_markdown(rows, config, extra)
    L += ["Files: figure2.png, figure3.png, fraction.png, results.csv, results.md.", ""]
    return "\n".join(L).encode()


def _issue8_markdown(
    rows: list[dict[str, Any]], config: Config, extra: dict[str, Any]
) -> list[str]:
    r8 = [r for r in rows if r["experiment"] == "issue8"]
    if not r8:
        return []
    L = ["## Issue 8: pre-images, temporal windows and scikit-learn's KernelPCA", ""]
    L += [
        "Each row is tuned on the training trial only (subsampled to at most "
        f"{config.issue8_max_frames} frames; {config.n_splits} held-out contiguous blocks, all "
        "their frames, the same synthetic noise for every method; windowed models fit on the "
        "frames on each side of a block separately, never on windows across the cut), refitted "
        "on the whole training trial and applied once to the noisy test trial. Grids: sigma "
        f"factors {list(config.issue8_sigma_factors)} of the median distance (between windows "
        f"for windowed models), k in {list(config.issue8_k_values)}, windows "
        f"{list(config.issue8_windows)} (the windowed fixed point with sigma factors "
        f"{list(config.issue8_window_sigma_factors)}), Kwok-Tsang per frame with n_neighbors "
        f"in {list(config.issue8_kt_neighbors)}, learned pre-image width 1 or 2 x the median "
        f"feature-space distance and alpha in {list(config.issue8_alphas)}; scikit-learn "
        "KernelPCA (rbf, fit_inverse_transform=True): gamma = 1/(2 sigma^2) on the same sigma "
        f"factors, alpha in {list(config.issue8_sklearn_alphas)}, the same k. 'gkpca tuned' is "
        "the candidate with the best cross-validated error over all the gkpca searches (PCA, "
        "KPCA, GKPCA, all pre-images and windows): what the tuner picks from training data.",
        "",
    ]
    if extra.get("issue8_note"):
        L += [f"Note: {extra['issue8_note']}", ""]
    body = []
    for r in r8:
        cell = [
            x for x in r8 if x["motion"] == r["motion"] and x["noise_level"] == r["noise_level"]
        ]
        pca = next((x["mse"] for x in cell if x["method"] == "PCA"), float("nan"))
        skl = next((x["mse"] for x in cell if x["method"] == "scikit-learn KernelPCA"), None)
        body.append(
            [
                r["motion"],
                _f(r["noise_level"], 3),
                r["method"],
                _f(r["mse"]),
                _f(r.get("cv_mse", "")),
                f"{r['mse'] / pca:.3f}",
                "" if skl is None else f"{r['mse'] / skl:.3f}",
                r.get("picked") or r.get("params", ""),
            ]
        )
    L += _md_table(
        ["motion", "level", "method", "test mse", "cv mse", "/ PCA", "/ sklearn", "parameters"],
        body,
    )
    L.append("")
    return L


def run(
    out_dir: str | os.PathLike[str],
    data_dir: str | os.PathLike[str] | None = None,
    config: Config = Config(),
    *,
    progress: bool = True,
    stream: Any = None,
) -> Report:
    """Run every experiment and write the figures and tables into ``out_dir``.

    Parameters
    ----------
    out_dir : path
        Output folder (created if missing).
    data_dir : path or None
        Folder with the CMU files of :data:`CMU_FILES`; None: the procedural motions.
    config : Config
        Settings (:data:`QUICK` for a smoke run).
    progress : bool
        Progress lines on ``stream`` (default stderr).

    Returns
    -------
    Report

    Examples
    --------
    >>> import tempfile
    >>> from dataclasses import replace
    >>> with tempfile.TemporaryDirectory() as d:  # doctest: +SKIP
    ...     r = run(d, config=replace(QUICK, procedural_frames=100), progress=False)
    ...     sorted(p.name for p in r.files.values())
    ['figure2.png', 'figure3.png', 'fraction.png', 'results.csv', 'results.md']
    """
    if not isinstance(config, Config):
        raise InputError(f"config must be a gkpca.experiments.Config, got {config!r}")
    if config.moderate_level not in config.noise_levels:
        raise InputError(
            f"config.moderate_level {config.moderate_level} is not one of config.noise_levels "
            f"{config.noise_levels}"
        )
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"out_dir {out} exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    log = _Log(progress, stream)
    t_start = time.perf_counter()
    if data_dir is None:
        trials = procedural_trials(config)
        source = "procedural motions (gkpca.mocap.procedural), no CMU files"
    else:
        trials = cmu_trials(data_dir, config)
        source = f"CMU files in {Path(data_dir)}"
    log(f"data: {source}")
    li = config.noise_levels.index(config.moderate_level)
    rows: list[dict[str, Any]] = []
    extra: dict[str, Any] = {}
    for mi, trial in enumerate(trials):
        tuned, stds, _ = _tune_all(trial, config, log, mi)
        log(f"{trial.motion}: Figure 2 (both protocols)")
        rows += _figure2(trial, tuned, stds, config, mi)
        log(f"{trial.motion}: fraction sweep")
        rows += _fraction_sweep(trial, tuned, stds, config, li, mi)
        if trial.motion == "walking":
            log("walking: Figure 3 top (feature-space noise)")
            fe, worst = _figure3_feature(trial, tuned, config, li, mi)
            rows += fe
            extra["preimage_check"] = worst
        if config.issue8:
            log(f"{trial.motion}: issue 8 table (pre-images, windows, scikit-learn)")
            rows8, note = _issue8(trial, config, log, mi)
            rows += rows8
            extra["issue8_note"] = note
        if trial.cost is not None:
            log(f"{trial.motion}: Figure 3 bottom (cost vs training size, {trial.cost_label})")
            rows += _figure3_cost(trial, tuned, config, li, mi, log)
    checks = _checks(rows)
    log("writing figures and tables")
    files = _plots(rows, out, [t.motion for t in trials])
    elapsed = time.perf_counter() - t_start
    files["csv"] = out / "results.csv"
    write_atomic(files["csv"], _csv(rows))
    files["md"] = out / "results.md"
    write_atomic(files["md"], _markdown(rows, checks, trials, config, source, elapsed, extra))
    log(f"done in {elapsed:.0f} s: {', '.join(p.name for p in files.values())}")
    return Report(rows, files, checks, elapsed, config)
