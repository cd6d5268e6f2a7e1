"""The compared methods: temporal filters (fixed, test-tuned) and models fitted on training
motion (the seed's PCA / KPCA / GKPCA, scikit-learn's KernelPCA, the new default).

Temporal filters never see training data. "Test-tuned" filters pick, per noisy test clip, the
grid value whose output is closest (pose MSE) to the clip's clean version: a best case for
them that no user has. The Winter-cutoff Butterworth is the biomechanics default (order 2,
cutoff by Winter's residual analysis); its cutoff is also on the tuned Butterworth's grid.

The seed's models are tuned the way ``gkpca reproduce`` tunes them
(:func:`gkpca.experiments._tune_all`: held-out blocks of the training motion, synthetic noise
at the tested level, so they are told the true noise level), then refitted on all the training
frames. The new default (:class:`gkpca.MotionDenoiser`) is fitted once per training set and
is told nothing about the noise.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import experiments, temporal
from .._base import mean_squared_error, median_distance
from ..tuning import tune_levels
from .protocol import Config, TrainSet

__all__ = [
    "FILTERS",
    "MODELS",
    "DEFAULT",
    "TUNED_FILTERS",
    "FilterRun",
    "filter_runs",
    "temporal_outputs",
    "ModelBank",
]

#: The new default's row name.
DEFAULT = "MotionDenoiser (new default)"
#: Rows of the temporal methods, in table order.
FILTERS = (
    "Butterworth (Winter)",
    "Butterworth (test-tuned)",
    "Savitzky-Golay (test-tuned)",
    "Gaussian (test-tuned)",
    "RTS smoother",
)
#: The test-tuned filters (the targets compare the new default with the best of them).
TUNED_FILTERS = FILTERS[1:4]
#: Rows of the fitted models, in table order.
MODELS = ("PCA", "scikit-learn KernelPCA", "KPCA", "GKPCA (30%)", DEFAULT)


# --------------------------------------------------------------------------- temporal
@dataclass
class Output:
    """A method's de-noised poses and what it chose."""

    poses: NDArray[np.float64] | None
    params: str = ""
    seconds: float = float("nan")
    extra: dict[str, Any] = field(default_factory=dict)
    error: str = ""
    cpu_seconds: float = float("nan")


def _best(
    noisy: NDArray[np.float64],
    clean: NDArray[np.float64],
    apply: Callable[[Any], NDArray[np.float64]],
    grid: list[Any],
    fmt: Callable[[Any], str],
) -> tuple[Output, list[tuple[Any, float]]]:
    """The grid value whose output is closest to the clean clip (ties: the first)."""
    tried: list[tuple[Any, float, NDArray[np.float64]]] = []
    for g in grid:
        Z = np.asarray(apply(g), dtype=float)
        tried.append((g, mean_squared_error(clean, Z), Z))
    g, _, Z = min(tried, key=lambda t: t[1])
    return Output(Z, fmt(g)), [(t[0], t[1]) for t in tried]


@dataclass
class FilterRun:
    """One temporal filter run on its own: its output and, for a test-tuned filter, the grid
    scores (``(value, pose MSE)`` per grid value); or the exception it raised (then
    ``output`` is None)."""

    output: Output | None = None
    grid: list[tuple[Any, float]] | None = None
    exception: Exception | None = None


def filter_runs(
    noisy: NDArray[np.float64], clean: NDArray[np.float64], fps: float, config: Config
) -> Iterator[tuple[str, FilterRun]]:
    """Each temporal filter of :data:`FILTERS` on one noisy clip, run on its own and yielded
    in table order with its :class:`FilterRun`.

    A filter that raises yields its exception and the next ones still run. Winter's cutoff
    is computed once, for the Winter Butterworth and as a value on the tuned Butterworth's
    grid (cutoffs below ``0.45 × fps``); when it raises, the Winter row has its exception
    and the tuned grid is the configured cutoffs alone.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 4 * np.pi, 240)
    >>> clean = np.c_[np.sin(t), np.cos(t)]
    >>> noisy = clean + np.random.default_rng(0).normal(0, 0.1, clean.shape)
    >>> runs = dict(filter_runs(noisy, clean, 120.0, Config()))
    >>> list(runs) == list(FILTERS), runs["RTS smoother"].exception is None
    (True, True)
    >>> runs["Butterworth (Winter)"].output.params.startswith("cutoff=")
    True
    """
    T = temporal
    n = noisy.shape[0]
    winter: float | None = None
    try:
        winter = float(T.winter_cutoff(noisy, fps, order=2))
    except Exception as exc:  # the Winter row's error
        winter_error = exc

    def butterworth_winter() -> tuple[Output, None]:
        if winter is None:
            raise winter_error
        Z = np.asarray(T.butterworth(noisy, fps, cutoff=winter, order=2), dtype=float)
        return Output(Z, f"cutoff={winter:.3g} Hz"), None

    cut = sorted(
        {c for c in config.butterworth_cutoffs if c < 0.45 * fps}
        | (set() if winter is None else {winter})
    )
    po = config.savgol_polyorder
    wins = [w for w in config.savgol_windows if po < w <= n and w % 2 == 1]

    def rts() -> tuple[Output, None]:
        Z = np.asarray(T.rts_smooth(noisy, fps), dtype=float)
        return Output(Z, "noise std estimated, process std from Winter's cutoff"), None

    runs: dict[str, Callable[[], tuple[Output, list[tuple[Any, float]] | None]]] = {
        "Butterworth (Winter)": butterworth_winter,
        "Butterworth (test-tuned)": lambda: _best(
            noisy,
            clean,
            lambda c: T.butterworth(noisy, fps, cutoff=float(c), order=2),
            cut,
            lambda c: f"cutoff={c:.3g} Hz",
        ),
        "Savitzky-Golay (test-tuned)": lambda: _best(
            noisy,
            clean,
            lambda w: T.savgol(noisy, int(w), polyorder=po),
            wins,
            lambda w: f"window={w}, polyorder={po}",
        ),
        "Gaussian (test-tuned)": lambda: _best(
            noisy,
            clean,
            lambda s: T.gaussian(noisy, float(s)),
            list(config.gaussian_sigmas),
            lambda s: f"sigma={s:g} frames",
        ),
        "RTS smoother": rts,
    }
    for name in FILTERS:
        try:
            out, grid = runs[name]()
        except Exception as exc:  # this filter's row only
            yield name, FilterRun(exception=exc)
            continue
        yield name, FilterRun(out, grid)


def temporal_outputs(
    noisy: NDArray[np.float64], clean: NDArray[np.float64], fps: float, config: Config
) -> tuple[dict[str, Output], dict[str, list[tuple[Any, float]]]]:
    """Every temporal method's output on one noisy clip; also each tuned filter's grid scores.

    The filters are :func:`filter_runs`'s; the first one that raises ends the call with its
    exception.

    Examples
    --------
    >>> import numpy as np
    >>> drift = np.cumsum(np.random.default_rng(1).normal(0, 0.01, (200, 3)), axis=0)
    >>> out, grids = temporal_outputs(drift + 0.001, drift, 60.0, Config())
    >>> sorted(out) == sorted(FILTERS), sorted(grids) == sorted(TUNED_FILTERS)
    (True, True)
    """
    out: dict[str, Output] = {}
    grids: dict[str, list[tuple[Any, float]]] = {}
    for name, run in filter_runs(noisy, clean, fps, config):
        if run.exception is not None:
            raise run.exception
        assert run.output is not None
        out[name] = run.output
        if run.grid is not None:
            grids[name] = run.grid
    return out, grids


# --------------------------------------------------------------------------- models
def _motion_denoiser() -> Any:
    """``gkpca.MotionDenoiser`` (branch auto), or None before it is merged."""
    import gkpca

    return getattr(gkpca, "MotionDenoiser", None)


class ModelBank:
    """The models fitted on one training set: per noise level for the seed-style ones (told
    the level), once for the new default.

    Parameters
    ----------
    train : TrainSet
    config : Config
    index : int
        The training set's number (derives the tuners' seeds).
    log : callable
        Progress lines.
    """

    def __init__(self, train: TrainSet, config: Config, index: int, log: Any) -> None:
        self.train = train
        self.config = config
        self.notes: list[str] = []
        self.fit_seconds: dict[str, float] = {}
        X = train.poses
        self.stds = [lv * train.sd for lv in config.levels]
        exp = experiments.Config(
            noise_levels=tuple(config.levels),
            moderate_level=config.levels[0],
            gkpca_fraction=config.gkpca_fraction,
            n_splits=config.n_splits,
            max_eval_frames=config.max_eval_frames,
            sigma_factors=config.sigma_factors,
            k_values=config.k_values,
            seed=config.seed,
        )
        trial = experiments.Trial(train.key, X, X[:1], train.label, "")
        t0 = time.perf_counter()
        self.seed_models, _, _ = experiments._tune_all(trial, exp, log, 100 + index)
        self.fit_seconds["seed models (PCA, KPCA, GKPCA), all levels"] = time.perf_counter() - t0
        self.sklearn = self._fit_sklearn(X, index, log)
        self.default = None
        self.default_fit_seconds = self.default_fit_cpu = float("nan")
        MD = _motion_denoiser()
        if MD is None:
            self.notes.append(
                "gkpca.MotionDenoiser is not available (branch auto not merged): its rows are "
                "missing and its targets are n/a."
            )
        else:
            log(f"{train.key}: fitting {MD.__name__} on {X.shape[0]} frames")
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                self.default = MD(fps=train.fps, **dict(config.default_params)).fit(X)
            except Exception as exc:  # reported, the other methods still run
                self.notes.append(
                    f"{train.key}: {MD.__name__}.fit failed ({type(exc).__name__}: {exc}); its "
                    "rows are missing and its targets are n/a."
                )
                return
            self.default_fit_seconds = time.perf_counter() - t0  # tuning included
            self.default_fit_cpu = time.process_time() - c0
            log(f"{train.key}: {MD.__name__} fitted in {self.default_fit_seconds:.1f} s")

    def _fit_sklearn(self, X: NDArray[np.float64], index: int, log: Any) -> list[Any] | None:
        try:
            import sklearn  # noqa: F401
        except ImportError:
            self.notes.append("scikit-learn is not installed: its KernelPCA rows are skipped.")
            return None
        c = self.config
        med = median_distance(X)
        grid = {
            "gamma": [1.0 / (2.0 * (f * med) ** 2) for f in c.sklearn_sigma_factors],
            "alpha": list(c.sklearn_alphas),
            "n_components": [k for k in c.sklearn_k_values if k < X.shape[0]] or [8],
        }
        t0 = time.perf_counter()
        log(f"{self.train.key}: tuning scikit-learn KernelPCA")
        with _one_blas_thread():
            models = tune_levels(
                experiments._SklearnKPCA(),
                X,
                self.stds,
                grid,
                c.n_splits,
                experiments._derive(c.seed, 17, 200 + index),
                max_eval_frames=c.max_eval_frames,
            )
        self.fit_seconds["scikit-learn KernelPCA, all levels"] = time.perf_counter() - t0
        return models

    def outputs(self, noisy: NDArray[np.float64], li: int) -> dict[str, Output]:
        """Every model's output on one noisy clip at level index ``li``."""
        out: dict[str, Output] = {}
        for name, key in (("PCA", "PCA"), ("KPCA", "KPCA"), ("GKPCA (30%)", "GKPCA")):
            est = self.seed_models[key][li]
            out[name] = _run(est, noisy, _seed_params(est, self.train.poses))
        if self.sklearn is not None:
            est = self.sklearn[li]
            with _one_blas_thread():
                out["scikit-learn KernelPCA"] = _run(
                    est, noisy, experiments._params_text(est.best_params_)
                )
        if self.default is not None:
            o = _run(self.default, noisy, "")
            if o.error:
                out[DEFAULT] = o
                return out
            info = getattr(self.default, "denoise_info_", None)
            o.params = _info_text(info)
            o.extra = {
                "noise_estimate": getattr(info, "noise_level", ""),
                "n_fallback": getattr(info, "n_fallback", ""),
            }
            out[DEFAULT] = o
        return out


def _one_blas_thread() -> Any:
    """One BLAS thread for scikit-learn: on a shared 2-core machine its threaded dense
    eigensolver runs about 15 times slower than single-threaded."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1)


def _run(est: Any, noisy: NDArray[np.float64], params: str) -> Output:
    """De-noise; a method that raises gets an output without poses and the error (one
    method's failure is reported in its cells, not the end of the evaluation)."""
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        Z = np.asarray(est.denoise(noisy), dtype=float)
    except Exception as exc:  # reported per cell
        return Output(None, params, error=f"{type(exc).__name__}: {exc}")
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return Output(Z, params, wall, cpu_seconds=cpu)


def _seed_params(est: Any, X: NDArray[np.float64]) -> str:
    d = experiments._describe(est, X)
    parts = [f"k={d['n_components']}"]
    if d["sigma_factor"] != "":
        parts.append(f"sigma={d['sigma_factor']:.3g} x median")
    if d["n_basis"] != "":
        parts.append(f"M={d['n_basis']}")
    return ", ".join(parts)


def _info_text(info: Any) -> str:
    """A compact account of what the new default did (the full one: ``info.summary()``)."""
    if info is None:
        return ""
    s = getattr(info, "setting", {}) or {}
    parts = [f"est. noise {getattr(info, 'noise_level', float('nan')):.3g}", str(s.get("stage"))]
    if s.get("stage") != "temporal":
        parts.append(f"w={s.get('window')} k={s.get('n_components')}")
    parts.append(f"alpha={s.get('alpha', float('nan')):.2f}")
    parts.append(f"{getattr(info, 'n_fallback', '?')} fell back")
    return ", ".join(parts)
