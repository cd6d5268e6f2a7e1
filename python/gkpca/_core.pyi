"""Type stubs of the Rust extension ``gkpca._core`` (engine bindings)."""

import os
from collections.abc import Callable
from typing import Any, final

import numpy as np
from numpy.typing import NDArray

_F64 = NDArray[np.float64]

__all__ = [
    "InputError",
    "NumericalError",
    "KernelPcaModel",
    "PcaModel",
    "kernel_block",
    "gram",
    "GreedyKpcaModel",
    "greedy_select",
    "BasisCoordinates",
    "LearnedPreimageModel",
    "butterworth",
    "butter_sos",
    "winter_analysis",
    "savgol",
    "gaussian",
    "rts_smooth",
    "estimate_noise",
    "raw_noise",
    "noise_floor_ratio",
    "noise_and_excess",
    "SelectShard",
    "combine_stats",
    "select_count_limit",
    "select_stop",
    "SHARD_CHUNK",
    "RANK_RTOL",
    "preimage_methods",
    "preimage_starts",
    "WINDOW_CHUNK",
    "DEFAULT_COMPONENTS",
    "stack_windows",
    "window_counts",
    "denoise_windowed",
    "fill_candidates",
    "MotionPrior",
    "WienerSmoother",
    "WienerFilter",
    "fill_gaps",
    "interpolate_gaps",
    "detect_outliers",
    "read_model_file",
    "decode_model_file",
    "write_model_file",
    "encode_model_file",
]

class InputError(ValueError): ...
class NumericalError(RuntimeError): ...

def kernel_block(
    a: _F64,
    b: _F64,
    kernel: str = "gaussian",
    sigma: float = 1.0,
    degree: int = 3,
    gamma: float = 1.0,
    coef0: float = 1.0,
    n_jobs: int | None = None,
) -> _F64: ...
def gram(
    x: _F64,
    kernel: str = "gaussian",
    sigma: float = 1.0,
    degree: int = 3,
    gamma: float = 1.0,
    coef0: float = 1.0,
    n_jobs: int | None = None,
) -> _F64: ...

@final
class KernelPcaModel:
    @staticmethod
    def fit(
        x: _F64,
        n_components: int,
        kernel: str = "gaussian",
        sigma: float = 1.0,
        degree: int = 3,
        gamma: float = 1.0,
        coef0: float = 1.0,
        eigen_solver: str = "auto",
        n_jobs: int | None = None,
    ) -> KernelPcaModel: ...
    @staticmethod
    def from_parts(
        x_train: _F64,
        alpha: _F64,
        eigenvalues: _F64,
        col_mean: _F64,
        k_mean: float,
        kernel: str = "gaussian",
        sigma: float = 1.0,
        degree: int = 3,
        gamma: float = 1.0,
        coef0: float = 1.0,
    ) -> KernelPcaModel: ...
    def transform(
        self, x: _F64, n_components: int | None = None, n_jobs: int | None = None
    ) -> _F64: ...
    def gamma(
        self, x: _F64, n_components: int | None = None, n_jobs: int | None = None
    ) -> _F64: ...
    def feature_space_error(
        self, x: _F64, n_components: int | None = None, n_jobs: int | None = None
    ) -> _F64: ...
    def denoise(
        self,
        x: _F64,
        max_iter: int = 500,
        tol: float = 1e-07,
        init: str = "input",
        n_components: int | None = None,
        n_jobs: int | None = None,
    ) -> tuple[_F64, dict[str, Any]]: ...
    def basis_coordinates(
        self, n_components: int | None = None, n_jobs: int | None = None
    ) -> BasisCoordinates: ...
    def learn_preimage(
        self,
        sigma: float | None = None,
        alpha: float = 0.0001,
        n_components: int | None = None,
        coords: BasisCoordinates | None = None,
        n_jobs: int | None = None,
    ) -> LearnedPreimageModel: ...
    def denoise_with(
        self,
        x: _F64,
        preimage: str = "fixed-point",
        max_iter: int = 500,
        tol: float = 1e-07,
        init: str = "input",
        lam: float = 0.0,
        n_neighbors: int = 10,
        n_components: int | None = None,
        learned: LearnedPreimageModel | None = None,
        coords: BasisCoordinates | None = None,
        n_jobs: int | None = None,
    ) -> tuple[_F64, dict[str, Any]]: ...
    def preimage_from_gamma(
        self,
        x: _F64,
        gamma: _F64,
        max_iter: int = 500,
        tol: float = 1e-07,
        init: str = "input",
        lam: float = 0.0,
        n_jobs: int | None = None,
    ) -> tuple[_F64, dict[str, Any]]: ...
    @property
    def x_train(self) -> _F64: ...
    @property
    def alpha(self) -> _F64: ...
    @property
    def eigenvalues(self) -> _F64: ...
    @property
    def col_mean(self) -> _F64: ...
    @property
    def k_mean(self) -> float: ...
    @property
    def n_components(self) -> int: ...

@final
class PcaModel:
    @staticmethod
    def fit(x: _F64, n_components: int) -> PcaModel: ...
    @staticmethod
    def from_parts(mean: _F64, components: _F64, explained_variance: _F64) -> PcaModel: ...
    def transform(self, x: _F64) -> _F64: ...
    def denoise(self, x: _F64) -> _F64: ...
    @property
    def mean(self) -> _F64: ...
    @property
    def components(self) -> _F64: ...
    @property
    def explained_variance(self) -> _F64: ...

def preimage_methods() -> list[str]:
    """The pre-image methods' names, as the engine parses them (``preimage``)."""
    ...

def preimage_starts() -> list[str]:
    """The fixed point's starts' names, as the engine parses them (``init``)."""
    ...

# ---- temporal windows (rust/gkpca-python/src/windows.rs) -----------------------------------
WINDOW_CHUNK: int
DEFAULT_COMPONENTS: int

def stack_windows(a: _F64, window: int) -> _F64: ...
def window_counts(n: int, window: int) -> _F64: ...
def denoise_windowed(
    a: _F64,
    window: int,
    denoise_rows: Callable[[_F64], tuple[_F64, Any]],
    chunk: int,
) -> tuple[_F64, list[Any]]: ...

# ---- greedy KPCA (rust/gkpca-python/src/greedy.rs) ------------------------------------------
_I64 = NDArray[np.int64]

def greedy_select(
    x: _F64,
    kernel: str = "gaussian",
    sigma: float = 1.0,
    degree: int = 3,
    gamma: float = 1.0,
    coef0: float = 1.0,
    selection: str = "greedy",
    lookahead: int = 10,
    n_basis: int | None = None,
    fraction: float | None = None,
    tol: float | None = None,
    tol_mean: float | None = None,
    seed: int = 0,
    return_factor: bool = False,
    n_jobs: int | None = None,
    blocked: bool = True,
) -> dict[str, Any]: ...

@final
class GreedyKpcaModel:
    @staticmethod
    def fit(
        x: _F64,
        n_components: int | None = None,
        default_components: int | None = None,
        basis: str = "subset",
        kernel: str = "gaussian",
        sigma: float = 1.0,
        degree: int = 3,
        gamma: float = 1.0,
        coef0: float = 1.0,
        selection: str = "greedy",
        lookahead: int = 10,
        n_basis: int | None = None,
        fraction: float | None = None,
        tol: float | None = None,
        tol_mean: float | None = None,
        seed: int = 0,
        eigen_solver: str = "auto",
        n_jobs: int | None = None,
    ) -> GreedyKpcaModel: ...
    @staticmethod
    def fit_subset(
        x_basis: _F64,
        indices: _I64,
        residual_mean: _F64,
        residual_max: _F64,
        stop: str,
        n_components: int | None,
        default_components: int | None = None,
        kernel: str = "gaussian",
        sigma: float = 1.0,
        degree: int = 3,
        gamma: float = 1.0,
        coef0: float = 1.0,
        eigen_solver: str = "auto",
        n_jobs: int | None = None,
    ) -> GreedyKpcaModel: ...
    @staticmethod
    def from_parts(
        x_basis: _F64,
        alpha: _F64,
        eigenvalues: _F64,
        mean_coef: _F64,
        basis: str = "subset",
        indices: _I64 | None = None,
        residual_mean: _F64 | None = None,
        residual_max: _F64 | None = None,
        stop: str = "count",
        kernel: str = "gaussian",
        sigma: float = 1.0,
        degree: int = 3,
        gamma: float = 1.0,
        coef0: float = 1.0,
    ) -> GreedyKpcaModel: ...
    def transform(
        self, x: _F64, n_components: int | None = None, n_jobs: int | None = None
    ) -> _F64: ...
    def gamma(
        self, x: _F64, n_components: int | None = None, n_jobs: int | None = None
    ) -> _F64: ...
    def feature_space_error(
        self, x: _F64, n_components: int | None = None, n_jobs: int | None = None
    ) -> _F64: ...
    def denoise(
        self,
        x: _F64,
        max_iter: int = 500,
        tol: float = 1e-07,
        init: str = "input",
        n_components: int | None = None,
        n_jobs: int | None = None,
    ) -> tuple[_F64, dict[str, Any]]: ...
    def basis_coordinates(
        self, n_components: int | None = None, n_jobs: int | None = None
    ) -> BasisCoordinates: ...
    def learn_preimage(
        self,
        sigma: float | None = None,
        alpha: float = 0.0001,
        n_components: int | None = None,
        coords: BasisCoordinates | None = None,
        n_jobs: int | None = None,
    ) -> LearnedPreimageModel: ...
    def denoise_with(
        self,
        x: _F64,
        preimage: str = "fixed-point",
        max_iter: int = 500,
        tol: float = 1e-07,
        init: str = "input",
        lam: float = 0.0,
        n_neighbors: int = 10,
        n_components: int | None = None,
        learned: LearnedPreimageModel | None = None,
        coords: BasisCoordinates | None = None,
        n_jobs: int | None = None,
    ) -> tuple[_F64, dict[str, Any]]: ...
    def preimage_from_gamma(
        self,
        x: _F64,
        gamma: _F64,
        max_iter: int = 500,
        tol: float = 1e-07,
        init: str = "input",
        lam: float = 0.0,
        n_jobs: int | None = None,
    ) -> tuple[_F64, dict[str, Any]]: ...
    @property
    def x_basis(self) -> _F64: ...
    @property
    def alpha(self) -> _F64: ...
    @property
    def eigenvalues(self) -> _F64: ...
    @property
    def mean_coef(self) -> _F64: ...
    @property
    def n_components(self) -> int: ...
    @property
    def n_basis(self) -> int: ...
    @property
    def basis(self) -> str: ...
    @property
    def basis_indices(self) -> _I64 | None: ...
    @property
    def residual_mean(self) -> _F64 | None: ...
    @property
    def residual_max(self) -> _F64 | None: ...
    @property
    def stop(self) -> str | None: ...

# ---- end greedy KPCA --------------------------------------------------------------------------

# ---- further pre-images (rust/gkpca-python/src/preimages.rs) --------------------------------
@final
class BasisCoordinates:
    @property
    def beta(self) -> _F64: ...
    @property
    def residual(self) -> _F64: ...
    @property
    def n_components(self) -> int: ...

@final
class LearnedPreimageModel:
    @staticmethod
    def from_parts(
        beta: _F64, coef: _F64, mean: _F64, sigma: float, alpha: float
    ) -> LearnedPreimageModel: ...
    def predict(self, beta: _F64) -> _F64: ...
    @property
    def beta(self) -> _F64: ...
    @property
    def coef(self) -> _F64: ...
    @property
    def mean(self) -> _F64: ...
    @property
    def sigma(self) -> float: ...
    @property
    def alpha(self) -> float: ...
    @property
    def n_components(self) -> int: ...

# ---- end further pre-images -------------------------------------------------------------------

# Temporal filters and the noise estimator (rust/gkpca-python/src/temporal.rs).
def butterworth(
    x: _F64, fps: float, cutoff: float, order: int = 2, n_jobs: int | None = None
) -> _F64: ...
def butter_sos(order: int, cutoff: float, fps: float) -> _F64: ...
def winter_analysis(
    x: _F64,
    fps: float,
    order: int = 2,
    n_grid: int = 100,
    fit_from: float = 0.5,
    n_jobs: int | None = None,
) -> tuple[float, dict[str, Any]]: ...
def savgol(x: _F64, window_length: int, polyorder: int, n_jobs: int | None = None) -> _F64: ...
def gaussian(x: _F64, sigma: float, n_jobs: int | None = None) -> _F64: ...
def rts_smooth(
    x: _F64,
    fps: float,
    noise_std: list[float] | None = None,
    process_std: list[float] | None = None,
    cutoff: float | None = None,
    n_jobs: int | None = None,
) -> _F64: ...
def estimate_noise(x: _F64, fps: float, n_jobs: int | None = None) -> NDArray[np.float64]: ...
def raw_noise(x: _F64, n_jobs: int | None = None) -> NDArray[np.float64]: ...
def noise_floor_ratio(
    clean: _F64, fps: float, n_jobs: int | None = None
) -> NDArray[np.float64]: ...
def noise_and_excess(
    x: _F64, fps: float, ratio: NDArray[np.float64], n_jobs: int | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...

# ---- distributed selection (gkpca.distributed) ------------------------------------------------

SHARD_CHUNK: int
RANK_RTOL: float

_Stats = tuple[_F64, _I64, _F64, _F64]

@final
class SelectShard:
    def __new__(
        cls,
        x: _F64,
        start: int,
        capacity: int,
        kernel: str = "gaussian",
        sigma: float = 1.0,
        degree: int = 3,
        gamma: float = 1.0,
        coef0: float = 1.0,
    ) -> SelectShard: ...
    def diag_max(self) -> float: ...
    def set_rank_tol(self, rank_tol: float) -> None: ...
    def stats(self) -> _Stats: ...
    def row(self, i: int) -> dict[str, Any]: ...
    def step(self, index: int, x: _F64, sq: float, factor: _F64, residual: float) -> _Stats: ...
    def residuals(self) -> _F64: ...
    def factor(self) -> _F64: ...
    def memory_bytes(self) -> int: ...
    @property
    def start(self) -> int: ...
    @property
    def n_rows(self) -> int: ...
    @property
    def n_steps(self) -> int: ...

def combine_stats(
    max: _F64, argmax: _I64, sum: _F64, wsum: _F64
) -> tuple[float, int, float, float]: ...
def select_count_limit(
    n: int, n_basis: int | None = None, fraction: float | None = None
) -> int: ...
def select_stop(
    n: int,
    steps: int,
    residual_max: float,
    residual_mean: float,
    n_basis: int | None = None,
    fraction: float | None = None,
    tol: float | None = None,
    tol_mean: float | None = None,
) -> str | None: ...

@final
class WienerSmoother:
    """A clean motion's mean and lagged covariances, and the multichannel Wiener smoother
    built on them."""

    @staticmethod
    def fit(poses: _F64, max_lag: int = 6) -> WienerSmoother: ...
    @staticmethod
    def from_parts(mean: _F64, autocov: _F64, frames: int) -> WienerSmoother: ...
    def smooth(self, x: _F64, noise_std: _F64, half_window: int) -> _F64: ...
    def filter(self, noise_std: _F64, half_window: int) -> WienerFilter: ...
    @property
    def mean(self) -> _F64: ...
    @property
    def autocov(self) -> _F64: ...
    @property
    def frames(self) -> int: ...

@final
class WienerFilter:
    """A Wiener filter for one noise and half window."""

    def apply(self, x: _F64) -> _F64: ...
    @property
    def coef(self) -> _F64: ...
    @property
    def half_window(self) -> int: ...

@final
class MotionPrior:
    """The training motion's dynamics for runs of whole missing frames."""

    @staticmethod
    def fit(
        poses: _F64, variance: float | None = None, max_lag: int | None = None
    ) -> MotionPrior: ...
    @staticmethod
    def from_parts(mean: _F64, axes: _F64, autocov: _F64, frames: int) -> MotionPrior: ...
    @property
    def mean(self) -> _F64: ...
    @property
    def axes(self) -> _F64: ...
    @property
    def autocov(self) -> _F64: ...
    @property
    def frames(self) -> int: ...

def fill_gaps(
    model: KernelPcaModel | GreedyKpcaModel | PcaModel,
    x: _F64,
    n_components: int | None = None,
    window: int | None = None,
    lam: float | None = None,
    max_iter: int | None = None,
    tol: float | None = None,
    max_outer: int | None = None,
    outer_tol: float | None = None,
    fill_weight: float | None = None,
    margin: int | None = None,
    smooth: float | None = None,
    noise_std: _F64 | None = None,
    loss: str | None = None,
    threshold: float | None = None,
    group: int | None = None,
    rigid_threshold: float | None = None,
    length_threshold: float | None = None,
    n_jobs: int | None = None,
    reweight: bool | None = None,
    choose: bool = False,
    candidates: list[str] | None = None,
    parents: list[int] | None = None,
    prior: MotionPrior | None = None,
) -> tuple[
    _F64,
    NDArray[np.bool_],
    NDArray[np.bool_],
    _F64,
    int,
    list[tuple[int, int, int, int, bool, str, list[float], int, float, list[float]]],
]: ...
def detect_outliers(
    x: _F64,
    noise_std: _F64,
    threshold: float | None = None,
    rigid_threshold: float | None = None,
    length_threshold: float | None = None,
    group: int | None = None,
    n_jobs: int | None = None,
    parents: list[int] | None = None,
) -> tuple[NDArray[np.bool_], _F64, int]: ...
def fill_candidates() -> list[str]: ...
def interpolate_gaps(x: _F64, n_jobs: int | None = None) -> _F64: ...

# ---- model files (rust/gkpca-python/src/model_file.rs) --------------------------------------
def read_model_file(
    path: str | os.PathLike[str],
) -> tuple[str, dict[str, NDArray[np.float64] | NDArray[np.int64]]]: ...
def decode_model_file(
    blob: bytes, source: str = "<bytes>"
) -> tuple[str, dict[str, NDArray[np.float64] | NDArray[np.int64]]]: ...
def write_model_file(
    path: str | os.PathLike[str],
    header_json: str,
    arrays: dict[str, NDArray[np.float64] | NDArray[np.int64]],
) -> None: ...
def encode_model_file(
    header_json: str, arrays: dict[str, NDArray[np.float64] | NDArray[np.int64]]
) -> bytes: ...
