"""Missing values (``NaN``) and spikes: the routing of every estimator's ``denoise`` to the
engine's gap filling and spike detection (``gkpca::robust``, ``docs/gaps.md``).

A motion with ``NaN`` where values are missing is completed first by the fitted model: the
kernel distances use the observed values only (a masked kernel), the fixed-point pre-image
moves the missing values freely and ties the observed ones to the input, the temporal fill
(linear interpolation along frames) starts it and the model's estimate is joined to the
observed motion at both ends of each gap. With ``robust=True`` the engine's detector
(``gkpca::robust::detect``) flags joints far from their prediction from the neighbouring
frames (4 noise radii; joints of constant length, 3 radii and off their length: the engine's
``RobustOptions`` defaults)
and replaces them by that prediction. The
completed motion then takes the estimator's usual path, so a motion with no ``NaN`` and
``robust=False`` gives exactly the result it gave before.

Examples
--------
>>> import numpy as np, gkpca
>>> t = np.arange(300) / 30.0
>>> X = np.c_[np.cos(t), np.sin(t), np.sin(2 * t)]
>>> est = gkpca.KernelPCADenoiser(n_components=6, sigma=0.7).fit(X)
>>> Y = X.copy()
>>> Y[100:140, 2] = np.nan  # 40 frames of one value lost
>>> Z = est.denoise(Y)
>>> int(est.denoise_info_.filled.sum())
40
>>> # the gap comes out close to what de-noising the complete motion gives
>>> bool(np.abs(Z - est.denoise(X))[100:140, 2].max() < 0.15)
True
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core
from ._base import DenoiseInfo, check_float
from .exceptions import InputError

#: The gap-fill choice of ``denoise`` (True: by cross-validation on the take among every
#: candidate; a tuple of names: among those; False: the model's fill alone).
_CHOICE: contextvars.ContextVar[bool | tuple[str, ...]] = contextvars.ContextVar(
    "gkpca_fill_choice", default=True
)


@contextlib.contextmanager
def fill_choice(choose: bool | tuple[str, ...]) -> Iterator[None]:
    """Within the block, ``denoise`` chooses the gap fill as ``choose`` says (the
    evaluation's per-candidate rows and the tests; the default is True).

    Examples
    --------
    >>> with fill_choice(("spline",)):
    ...     _CHOICE.get()
    ('spline',)
    """
    token = _CHOICE.set(choose)
    try:
        yield
    finally:
        _CHOICE.reset(token)


@dataclass(frozen=True)
class GapFill:
    """How one gap was filled (the engine's choice by cross-validation on the take,
    ``gkpca::robust::complete_chosen``).

    Attributes
    ----------
    cols, frames : tuple of int
        The gap's values (columns) and frames, ``[start, end)``.
    whole : bool
        Whether the gap removes whole frames.
    method : str
        ``model`` (the masked-kernel fill), ``spline``, ``linear``, ``take_pca`` (PCA from the
        take's own components), ``train_pca`` (from the take's and the training poses'),
        ``segment`` (the take's most similar stretch), ``hankel`` and ``hankel_low``
        (the delay-embedded, singular-spectrum fill from the take's dynamics, with many or
        few components), ``prior`` (runs of whole frames from the training motion's
        dynamics, ``MotionDenoiser.motion_prior_``), or
        ``mix`` (a convex combination, see ``weights``).
    weights : tuple of float
        Weight of each candidate in the engine's order, ``_core.fill_candidates()``
        (non-negative, summing to 1).
    n_hidden : int
        Observed runs of the same joint and length hidden to choose (0: the fallback).
    hidden_rmse : float
        RMSE of the chosen fill on those hidden runs (NaN: none).
    candidate_rmse : tuple of float
        RMSE of each candidate alone on them (NaN: not run).
    """

    cols: tuple[int, int]
    frames: tuple[int, int]
    whole: bool
    method: str
    weights: tuple[float, ...]
    n_hidden: int
    hidden_rmse: float
    candidate_rmse: tuple[float, ...]

    @property
    def spline_hidden_rmse(self) -> float:
        """RMSE of the spline alone on the hidden runs."""
        return self.candidate_rmse[_core.fill_candidates().index("spline")]


def fill_counts(fills: Any) -> dict[str, int]:
    """Gaps per fill method of a tuple of :class:`GapFill` (most used first)."""
    counts: dict[str, int] = {}
    for f in fills or ():
        counts[f.method] = counts.get(f.method, 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def _fill_text(fills: Any) -> str:
    counts = fill_counts(fills)
    if not counts:
        return ""
    return ", fill: " + ", ".join(f"{m} {c}" for m, c in counts.items())


class _MaskCounts:
    """``n_filled`` and ``n_outliers`` of an info type with the masks ``filled`` and
    ``outliers`` (either may be None: 0)."""

    filled: Any
    outliers: Any

    @property
    def n_filled(self) -> int:
        """Values filled."""
        return int(np.count_nonzero(self.filled)) if self.filled is not None else 0

    @property
    def n_outliers(self) -> int:
        """Values flagged as outliers."""
        return int(np.count_nonzero(self.outliers)) if self.outliers is not None else 0


@dataclass(frozen=True, repr=False)
class GapInfo(_MaskCounts):
    """What the gap filling and the spike detection of the last ``denoise`` did.

    Attributes
    ----------
    filled : ndarray of bool, shape (n_frames, n_values)
        The values that were missing (``NaN``) and were filled.
    outliers : ndarray of bool, shape (n_frames, n_values)
        Observed values flagged as outliers (``robust=True``) and replaced by the fill.
    n_outer : int
        Refill passes of the engine (0: nothing was missing or flagged).
    fill_methods : tuple of GapFill
        How every gap was filled (empty when nothing was missing).

    Examples
    --------
    >>> import numpy as np
    >>> GapInfo(np.eye(2, dtype=bool), np.zeros((2, 2), bool), 1)
    GapInfo(filled=2 values in 2 frames, outliers=0 values in 0 frames)
    """

    filled: NDArray[np.bool_]
    outliers: NDArray[np.bool_]
    n_outer: int = 0
    fill_methods: tuple[GapFill, ...] = ()

    @property
    def filled_frames(self) -> NDArray[np.bool_]:
        """Frames with at least one filled value."""
        return np.asarray(self.filled.any(axis=1))

    @property
    def outlier_frames(self) -> NDArray[np.bool_]:
        """Frames with at least one outlier."""
        return np.asarray(self.outliers.any(axis=1))

    def summary(self) -> str:
        """One line: how many values and frames were filled and flagged."""
        return (
            f"filled={self.n_filled} values in {int(self.filled_frames.sum())} frames, "
            f"outliers={self.n_outliers} values in {int(self.outlier_frames.sum())} frames"
            f"{_fill_text(self.fill_methods)}"
        )

    def __repr__(self) -> str:
        return f"GapInfo({self.summary()})"

    __str__ = __repr__


@dataclass(frozen=True, repr=False)
class GapDenoiseInfo(DenoiseInfo, _MaskCounts):
    """:class:`DenoiseInfo` with the masks of :class:`GapInfo` (``filled``, ``outliers``)."""

    filled: NDArray[np.bool_] | None = None
    outliers: NDArray[np.bool_] | None = None
    fill_methods: tuple[GapFill, ...] = ()

    def __repr__(self) -> str:
        base = DenoiseInfo.__repr__(self)
        n_f = int(np.count_nonzero(self.filled)) if self.filled is not None else 0
        n_o = int(np.count_nonzero(self.outliers)) if self.outliers is not None else 0
        return f"{base[:-1]}, filled={n_f}, outliers={n_o})"

    __str__ = __repr__


def gap_line(info: Any, always: bool = False) -> str:
    """What ``gkpca denoise`` prints about the gaps and spikes of ``info`` ("" when nothing
    was filled or flagged, unless ``always``: the spikes were looked for)."""
    filled = getattr(info, "filled", None)
    outliers = getattr(info, "outliers", None)
    if filled is None or outliers is None:
        return ""
    if not (always or np.any(filled) or np.any(outliers)):
        return ""
    fills = tuple(getattr(info, "fill_methods", ()) or ())
    return GapInfo(np.asarray(filled), np.asarray(outliers), 0, fills).summary()


def as_motion(X: ArrayLike, n_features: int, name: str = "X") -> NDArray[np.float64]:
    """``X`` as a float 2-D array of ``n_features`` columns, ``NaN`` allowed, infinities not."""
    try:
        A = np.array(X, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as e:
        raise InputError(f"{name} must be a numeric array: {e}") from None
    if A.ndim != 2 or A.shape[0] == 0 or A.shape[1] == 0:
        raise InputError(f"{name} must be a non-empty 2-D array (frames x values), got {A.shape}")
    if A.shape[1] != n_features:
        raise InputError(
            f"{name} has {A.shape[1]} features, but the model is expecting {n_features} "
            f"features as input (values per pose; shape {A.shape})"
        )
    inf = np.isinf(A)
    if inf.any():
        r, c = np.argwhere(inf)[0]
        raise InputError(
            f"{name} holds {A[r, c]} at row {r}, column {c}; missing values must be NaN"
        )
    if np.isnan(A).all():
        raise InputError(f"every value of {name} is missing (NaN; shape {A.shape})")
    return A


def _needs(X: ArrayLike, robust: bool) -> bool:
    if not isinstance(robust, (bool, np.bool_)):
        raise InputError(f"robust must be True or False, got {robust!r}")
    if robust:
        return True
    if np.iscomplexobj(X):
        return False  # the estimator's own check names it (a cast would only warn)
    try:
        A = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError):
        return False  # the estimator's own check names the problem
    return bool(np.isnan(A).any())


def noise_of(A: NDArray[np.float64], noise_std: Any, fps: float = 120.0) -> NDArray[np.float64]:
    """The per-coordinate noise std: ``noise_std`` (scalar or one per column) or, when
    ``None``, :func:`gkpca.estimate_noise` of the linearly interpolated motion."""
    d = A.shape[1]
    if noise_std is None:
        from ._noise import estimate_noise

        filled = _core.interpolate_gaps(A)
        if filled.shape[0] < 8:
            raise InputError(
                f"X has {filled.shape[0]} frames; robust=True needs at least 8 to estimate "
                "the noise, or pass noise_std"
            )
        s = np.asarray(estimate_noise(filled, fps=fps), dtype=np.float64)
        pos = s[s > 0]
        floor = float(np.median(pos)) * 1e-3 if pos.size else 1e-12
        return np.maximum(s, floor)
    s = np.asarray(noise_std, dtype=np.float64)
    if s.ndim == 0:
        s = np.full(d, check_float(float(s), "noise_std", positive=True))
    if s.shape != (d,) or not np.all(np.isfinite(s)) or np.any(s < 0):
        raise InputError(f"noise_std must be a float > 0 or {d} finite values >= 0, got {s!r}")
    return s


def complete(
    model: Any,
    A: NDArray[np.float64],
    *,
    window: int | None = None,
    n_components: int | None = None,
    lam: float | None = None,
    robust: bool = False,
    noise_std: Any = None,
    fps: float = 120.0,
    n_jobs: int | None = None,
    choose: bool | tuple[str, ...] = True,
    parents: Any = None,
    prior: Any = None,
) -> tuple[NDArray[np.float64], GapInfo]:
    """Complete ``A`` (``NaN`` = missing) with the engine model ``model`` (a ``_core`` model);
    ``choose``: every gap's fill chosen by cross-validation on the take (the engine's), among
    the named candidates when a tuple (``GapFill.method`` names; one name forces it), not at
    all when False (the model's fill). ``window`` and ``lam`` left ``None`` take the engine's
    defaults (``CompleteOptions`` / ``FillOptions``); ``parents``: the rig's parent of every
    joint (``-1``: none), for the spike detector; ``prior``: a ``_core.MotionPrior`` of the
    training motion (the candidate ``prior`` for runs of whole frames)."""
    kw: dict[str, Any] = {}
    if robust:
        kw["noise_std"] = noise_of(A, noise_std, fps)
        kw["parents"] = parents_of(parents)
    poses, filled, outliers, _, n_outer, choices = _core.fill_gaps(
        model,
        np.ascontiguousarray(A),
        n_components=n_components,
        window=window,
        lam=lam,
        n_jobs=n_jobs,
        choose=bool(choose),
        candidates=list(choose) if isinstance(choose, (list, tuple)) else None,
        prior=prior,
        **kw,
    )
    fills = tuple(
        GapFill((c0, c1), (a, b), bool(wh), str(m), tuple(w), int(h), float(r), tuple(rs))
        for c0, c1, a, b, wh, m, w, h, r, rs in choices
    )
    return poses, GapInfo(np.asarray(filled), np.asarray(outliers), int(n_outer), fills)


def _kernel_lambda(est: Any) -> float:
    """The fidelity of the observed values: the estimator's ``preimage_lambda`` when > 0,
    else ``1 / sigma^2`` (a weight 1 against the kernel sum, which is at most 1)."""
    lam = float(getattr(est, "preimage_lambda", 0.0) or 0.0)
    if lam > 0:
        return lam
    sigma = float(getattr(est, "sigma_", 1.0))
    return 1.0 / (sigma * sigma) if sigma > 0 else 1.0


def parents_of(parents: Any) -> list[int] | None:
    """``parents`` (a rig's parent of every joint, ``-1``: none) as a list of ints for the
    engine, which checks its length and that it has no cycle; ``None`` stays ``None``."""
    if parents is None:
        return None
    a = np.asarray(parents)
    if a.ndim != 1 or not (a.size == 0 or np.issubdtype(a.dtype, np.integer)):
        raise InputError(f"parents must be a sequence of joint indices (-1: none), got {parents!r}")
    return [int(p) for p in a]


def estimator_fill(
    est: Any, X: ArrayLike, robust: bool, noise_std: Any = None, parents: Any = None
) -> tuple[Any, GapInfo | None]:
    """The hook at the start of an estimator's ``denoise``: ``(X, None)`` unchanged when
    nothing is missing and ``robust`` is off, else the completed motion and its
    :class:`GapInfo`."""
    if not _needs(X, robust):
        return X, None
    est._check_fitted()
    A = as_motion(X, int(est.n_features_in_))
    w = int(est._fitted_window())
    is_kernel = hasattr(est, "sigma_")
    return complete(
        est._model,
        A,
        window=w,
        lam=_kernel_lambda(est) if is_kernel else None,
        robust=robust,
        noise_std=noise_std,
        n_jobs=getattr(est, "n_jobs", None),
        choose=_CHOICE.get(),
        parents=parents,
    )


def attach(est: Any, info: Any, gaps: GapInfo | None, shape: tuple[int, ...]) -> Any:
    """The hook at the end of ``denoise``: ``info`` with the masks (all ``False`` when
    nothing was filled), kept in ``denoise_info_``."""
    if gaps is None:
        none = np.zeros(shape, dtype=bool)
        gaps = GapInfo(none, none.copy(), 0)
    if info is None:
        out: Any = gaps
    else:
        vals = {f.name: getattr(info, f.name) for f in fields(info)}
        out = GapDenoiseInfo(
            **vals, filled=gaps.filled, outliers=gaps.outliers, fill_methods=gaps.fill_methods
        )
    est.denoise_info_ = out
    return out


# ---------------------------------------------------------------------- MotionDenoiser
def _bone_lengths_observed(
    A: NDArray[np.float64], noise_std: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Median bone lengths over the frames where the bone is observed (noise share removed)."""
    n, d = A.shape
    sq = np.sum(A.reshape(n, d // 3, 3) ** 2, axis=2)  # NaN where any value is missing
    med = np.zeros(d // 3)
    ok = ~np.isnan(sq)
    for b in range(d // 3):
        if ok[:, b].any():
            med[b] = float(np.median(sq[ok[:, b], b]))
    share = np.sum(noise_std.reshape(d // 3, 3) ** 2, axis=1)
    return np.asarray(np.sqrt(np.maximum(med - share, 0.0)))


def _keep_lengths(
    Z: NDArray[np.float64], mask: NDArray[np.bool_], lengths: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Every bone (3-block) of ``Z`` with a value in ``mask`` rescaled to ``lengths``."""
    n, d = Z.shape
    B = Z.reshape(n, d // 3, 3).copy()
    sel = mask.reshape(n, d // 3, 3).any(axis=2) & (lengths[None, :] > 0)
    norm = np.sqrt(np.sum(B * B, axis=2))
    sel &= norm > 0
    f = np.where(sel, lengths[None, :] / np.where(sel, norm, 1.0), 1.0)
    return np.asarray((B * f[:, :, None]).reshape(n, d))


@dataclass(frozen=True)
class _MotionGaps:
    gaps: GapInfo
    lengths: NDArray[np.float64] | None


def motion_fill(
    est: Any, X: ArrayLike, robust: bool, noise_std: Any = None, parents: Any = None
) -> tuple[Any, _MotionGaps | None]:
    """The hook at the start of :meth:`MotionDenoiser.denoise`: the motion completed by the
    kernel model of the rung its (interpolated) noise level picks, with bones scaled to the
    training skeleton as ``denoise`` does; filled bones keep the input's lengths."""
    if not _needs(X, robust):
        return X, None
    est._check_fitted()
    A = as_motion(X, int(est.n_features_in_))
    n, d = A.shape
    fps = float(est.fps_)
    sig = noise_of(A, noise_std, fps)
    rung = est._rung(float(np.sqrt(np.mean(sig**2))))
    i = rung.get("model")
    model = est.models_[i] if i is not None else (est.models_[0] if est.models_ else None)
    if model is None or n < int(model.window_):
        raise InputError(
            f"X ({A.shape}) has missing values or robust=True, but this MotionDenoiser has "
            "no kernel model to fill them from"
        )
    scale_cols = np.ones(d)
    lengths = None
    if est.bone_lengths_ is not None and d % 3 == 0:
        lengths = _bone_lengths_observed(A, sig)
        lt = est.bone_lengths_
        ok = (lt > 1e-12 * max(1.0, float(lt.max()))) & (lengths > 0)
        scale_cols = np.repeat(np.where(ok, lt / np.where(ok, lengths, 1.0), 1.0), 3)
    lam = float(rung.get("preimage_lambda") or 0.0)
    if lam <= 0:
        lam = _kernel_lambda(model)
    filled, gaps = complete(
        model._model,
        A * scale_cols,
        window=int(model.window_),
        n_components=rung.get("n_components"),
        lam=lam,
        robust=robust,
        noise_std=sig * scale_cols,
        fps=fps,
        n_jobs=est.n_jobs,
        choose=_CHOICE.get(),
        parents=parents,
        prior=getattr(est, "motion_prior_", None),
    )
    filled = filled / scale_cols
    if lengths is not None:
        filled = _keep_lengths(filled, gaps.filled | gaps.outliers, lengths)
    return filled, _MotionGaps(gaps, lengths)


_MOTION_INFO: dict[str, type] = {}


def motion_finish(
    est: Any, Z: NDArray[np.float64], info: Any, extra: _MotionGaps | None
) -> tuple[NDArray[np.float64], Any]:
    """The hook at the end of :meth:`MotionDenoiser.denoise`: filled bones get the input's
    lengths back, ``info`` gains the masks ``filled`` and ``outliers``."""
    if extra is not None and extra.lengths is not None:
        Z = _keep_lengths(Z, extra.gaps.filled | extra.gaps.outliers, extra.lengths)
    if "cls" not in _MOTION_INFO:
        base = type(info)

        @dataclass(frozen=True, repr=False)
        class MotionGapInfo(base, _MaskCounts):  # type: ignore[valid-type,misc]
            """:class:`MotionDenoiseInfo` with the masks ``filled`` and ``outliers``."""

            filled: NDArray[np.bool_] | None = None
            outliers: NDArray[np.bool_] | None = None
            fill_methods: tuple[GapFill, ...] = ()

        _MOTION_INFO["cls"] = MotionGapInfo
    gaps = extra.gaps if extra is not None else None
    if gaps is None:
        none = np.zeros(Z.shape, dtype=bool)
        gaps = GapInfo(none, none.copy(), 0)
    vals = {f.name: getattr(info, f.name) for f in fields(info)}
    out = _MOTION_INFO["cls"](
        **vals, filled=gaps.filled, outliers=gaps.outliers, fill_methods=gaps.fill_methods
    )
    est.denoise_info_ = out
    return Z, out
