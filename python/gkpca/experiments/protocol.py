"""The experiments' protocol: settings (:class:`Config`, :data:`QUICK`), the trials (CMU
files or procedural motions), tuning every method on the training trial alone, and the
experiments themselves (Figure 2, Figure 3, the fraction sweep), each a list of result rows
(one per measured number, the columns of :data:`CSV_COLUMNS`)."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._base import mean_squared_error, median_distance
from .._estimators import KernelPCADenoiser, PCADenoiser
from .._greedy import GreedyKernelPCADenoiser
from ..exceptions import InputError
from ..tuning import _fit_fold, tune_levels
from .feature_noise import feature_noise_preimage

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
    compare_methods : bool
        Also run the method comparison (pre-images, temporal windows and scikit-learn's
        KernelPCA, each tuned): rows with ``experiment="methods"``.
    compare_levels, compare_max_frames, compare_sigma_factors, compare_k_values, \
compare_windows, compare_window_sigma_factors, compare_kt_neighbors, compare_alphas, \
compare_sklearn_alphas :
        The comparison's noise levels, training frames and tuning grids.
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
    compare_methods: bool = True
    compare_levels: tuple[float, ...] = (0.25, 0.5, 1.0)
    compare_max_frames: int = 600
    compare_sigma_factors: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    compare_k_values: tuple[int, ...] = (8, 16, 32, 64, 128, 256)
    compare_windows: tuple[int, ...] = (1, 3, 5, 7, 9)
    compare_window_sigma_factors: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0, 8.0)
    compare_kt_neighbors: tuple[int, ...] = (10, 20, 40, 80)
    compare_alphas: tuple[float, ...] = (1e-4, 1e-2)
    compare_sklearn_alphas: tuple[float, ...] = (1e-4, 1e-3, 1e-2, 1e-1, 1.0)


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
    compare_levels=(0.5, 1.0),
    compare_max_frames=200,
    compare_sigma_factors=(1.0, 2.0),
    compare_k_values=(8, 32),
    compare_windows=(1, 3),
    compare_window_sigma_factors=(1.0, 2.0),
    compare_kt_neighbors=(5, 10),
    compare_alphas=(1e-3,),
    compare_sklearn_alphas=(1e-3, 1.0),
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
    from .. import mocap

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
    from ..mocap import procedural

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
    from ..tuning import default_param_grid

    # the seed's per-frame fixed-point grid (the method comparison searches windows, pre-images)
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
    n_iter = getattr(getattr(est, "denoise_info_", None), "n_iter", None)  # PCA: none
    iters = float(np.mean(n_iter)) if n_iter is not None else float("nan")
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
