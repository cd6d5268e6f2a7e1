"""Synthetic corruption of pose matrices: Gaussian and AR(1) jitter, gaps and spikes.

Every function takes poses ``X`` (frames x values, float; NaN, already missing, stays NaN
except in :func:`add_spikes`, which needs complete poses) and a ``seed``, draws from
``numpy.random.default_rng(seed)`` only, and never changes ``X``: the same input and seed give
the same output. A *joint* is one 3-block of the pose vector (columns ``3j, 3j+1, 3j+2``, as
in :attr:`gkpca.mocap.Motion.pose_columns`). Masks are boolean arrays of ``X``'s shape, True
where a coordinate was corrupted (all three coordinates of a joint together).

- :func:`add_gaussian`: i.i.d. normal noise (the seed's model);
- :func:`add_ar1`: temporally correlated jitter, a stationary AR(1) process per coordinate;
- :func:`add_gaps`: runs of missing frames per joint (NaN), whole frames and the start or end
  of the take included;
- :func:`add_spikes`: a fraction of frames with some joints displaced, or jumping to another
  joint's place (swaps).

:func:`apply` runs one of them by name and returns a :class:`NoiseRecord` with the poses, the
mask, the model, its parameters and the seed (what ``gkpca noise`` prints and stores).

(``gkpca.estimate_noise`` is the engine's noise *estimate*; this module *adds* noise.)

Examples
--------
>>> import numpy as np
>>> from gkpca import noise
>>> X = np.zeros((200, 9))
>>> Xn, mask = noise.add_gaps(X, n_gaps=3, length=(5, 20), seed=1)
>>> bool(np.array_equal(np.isnan(Xn), mask))
True
>>> Xs, smask = noise.add_spikes(X, rate=0.05, magnitude=2.0, seed=1)
>>> int(smask.any(axis=1).sum())
10
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .exceptions import InputError

__all__ = [
    "add_gaussian",
    "add_ar1",
    "add_gaps",
    "add_spikes",
    "apply",
    "NoiseRecord",
    "MODELS",
]

#: The model names :func:`apply` (and ``gkpca noise --model``) accepts.
MODELS = ("gaussian", "ar1", "gaps", "spikes")


@dataclass
class NoiseRecord:
    """What :func:`apply` did.

    Attributes
    ----------
    poses : ndarray (frames, values)
        The corrupted poses (NaN where missing for ``gaps``).
    mask : ndarray of bool (frames, values)
        True where a coordinate was changed (``gaussian``/``ar1``: every coordinate).
    model : str
    params : dict
        The model's parameters as used.
    seed : int
    events : list of dict
        ``gaps``: one per gap (``joints``, ``start``, ``length``); ``spikes``: one per spiked
        joint (``frame``, ``joint``, ``swap_from`` or None).
    """

    poses: NDArray[np.float64]
    mask: NDArray[np.bool_]
    model: str
    params: dict[str, Any]
    seed: int
    events: list[dict[str, Any]] = field(default_factory=list)

    def summary(self) -> str:
        """One line: the model, its parameters, the seed and how much was changed.

        Examples
        --------
        >>> import numpy as np
        >>> r = apply("gaussian", np.zeros((10, 6)), seed=3, std=0.1)
        >>> r.summary()
        'gaussian noise (std=0.1), seed 3: 60 of 60 coordinates changed'
        """
        p = ", ".join(f"{k}={_fmt(v)}" for k, v in self.params.items())
        n, total = int(self.mask.sum()), self.mask.size
        s = f"{self.model} noise ({p}), seed {self.seed}: {n} of {total} coordinates changed"
        if self.model == "gaps":
            s += f" (set to NaN) in {len(self.events)} gaps"
        elif self.model == "spikes":
            nf = int(self.mask.any(axis=1).sum())
            nsw = sum(e["swap_from"] is not None for e in self.events)
            s += f" ({len(self.events)} spiked joints in {nf} frames, {nsw} swaps)"
        return s


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (tuple, list)):
        return "(" + ", ".join(_fmt(x) for x in v) + ")"
    return str(v)


# --------------------------------------------------------------------------- checks
def _poses(X: ArrayLike, finite: bool = True) -> NDArray[np.float64]:
    try:
        A = np.array(X, dtype=np.float64)  # a copy: the input is never changed
    except (TypeError, ValueError) as exc:
        raise InputError(f"X must be a numeric array of poses (frames x values): {exc}") from None
    if A.ndim != 2:
        raise InputError(f"X must be 2-D (frames x values), got shape {A.shape}")
    if A.shape[0] < 1 or A.shape[1] < 1:
        raise InputError(f"X is empty (shape {A.shape})")
    bad = ~np.isfinite(A) if finite else np.isinf(A)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        what = "a non-finite" if finite else "an infinite"
        raise InputError(f"X has {what} value at row {r}, column {c}")
    return A


def _joint_count(A: NDArray[np.float64]) -> int:
    if A.shape[1] % 3:
        raise InputError(
            f"X has {A.shape[1]} values per pose, not a multiple of 3: a joint is 3 consecutive "
            "coordinates"
        )
    return A.shape[1] // 3


def _nonneg(name: str, v: Any) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {v!r}") from None
    if not (np.isfinite(f) and f >= 0):
        raise InputError(f"{name} must be a finite number >= 0, got {v!r}")
    return f


def _fraction(name: str, v: Any) -> float:
    f = _nonneg(name, v)
    if f > 1:
        raise InputError(f"{name} must be in [0, 1], got {v!r}")
    return f


def _seed(seed: Any) -> int:
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise InputError(f"seed must be an integer, got {seed!r}")
    if seed < 0:
        raise InputError(f"seed must be >= 0, got {seed}")
    return int(seed)


def _joints(joints: Sequence[int] | None, n_joints: int) -> NDArray[np.int64]:
    if joints is None:
        return np.arange(n_joints)
    try:
        J = np.asarray(list(joints))
    except TypeError:
        raise InputError(f"joints must be a sequence of joint indices, got {joints!r}") from None
    if J.size == 0:
        raise InputError("joints is empty")
    if J.dtype.kind not in "iu":
        raise InputError(f"joints must be integer joint indices (3-blocks), got {joints!r}")
    bad = J[(J < 0) | (J >= n_joints)]
    if bad.size:
        raise InputError(f"joint index {int(bad[0])} is out of range: X has {n_joints} joints")
    return np.unique(J.astype(np.int64))


# --------------------------------------------------------------------------- jitter
def add_gaussian(X: ArrayLike, std: float, seed: int = 0) -> NDArray[np.float64]:
    """I.i.d. Gaussian noise: ``X + default_rng(seed).normal(0, std, X.shape)``.

    Parameters
    ----------
    X : array (frames, values)
    std : float
        Standard deviation per coordinate, in the poses' units (>= 0).
    seed : int

    Examples
    --------
    >>> import numpy as np
    >>> Xn = add_gaussian(np.zeros((4, 3)), 0.5, seed=7)
    >>> bool(np.array_equal(Xn, np.random.default_rng(7).normal(0, 0.5, (4, 3))))
    True
    """
    A = _poses(X, finite=False)
    s = _nonneg("std", std)
    return A + np.random.default_rng(_seed(seed)).normal(0.0, s, A.shape)


def add_ar1(X: ArrayLike, std: float, rho: float, seed: int = 0) -> NDArray[np.float64]:
    """Temporally correlated jitter: a stationary AR(1) process per coordinate.

    ``e[0] = std * z[0]``, ``e[t] = rho * e[t-1] + std * sqrt(1 - rho^2) * z[t]`` with ``z``
    i.i.d. standard normal: every ``e[t]`` has standard deviation ``std`` and the lag-``k``
    autocorrelation is ``rho^k``. ``rho = 0`` is :func:`add_gaussian`'s model (not its
    draws).

    Parameters
    ----------
    X : array (frames, values)
    std : float
        Stationary standard deviation per coordinate (>= 0).
    rho : float
        Lag-1 autocorrelation, ``-1 < rho < 1``.
    seed : int

    Examples
    --------
    >>> import numpy as np
    >>> e = add_ar1(np.zeros((20000, 1)), std=2.0, rho=0.9, seed=0)[:, 0]
    >>> round(float(e.std()), 1), round(float(np.corrcoef(e[1:], e[:-1])[0, 1]), 2)
    (2.0, 0.9)
    """
    A = _poses(X, finite=False)
    s = _nonneg("std", std)
    try:
        r = float(rho)
    except (TypeError, ValueError):
        raise InputError(f"rho must be a number, got {rho!r}") from None
    if not (-1.0 < r < 1.0):
        raise InputError(f"rho must be in (-1, 1) for a stationary process, got {rho!r}")
    z = np.random.default_rng(_seed(seed)).standard_normal(A.shape)
    e = np.empty_like(z)
    e[0] = s * z[0]
    innov = s * np.sqrt(1.0 - r * r)
    for t in range(1, A.shape[0]):
        e[t] = r * e[t - 1] + innov * z[t]
    return A + e


# --------------------------------------------------------------------------- gaps
def _gap_length(length: Any, n: int) -> tuple[int, int]:
    if isinstance(length, (int, np.integer)) and not isinstance(length, bool):
        lo = hi = int(length)
    else:
        try:
            lo, hi = (int(v) for v in length)
        except (TypeError, ValueError):
            raise InputError(
                f"length must be an integer or a (min, max) pair of integers, got {length!r}"
            ) from None
    if lo < 1 or hi < lo:
        raise InputError(f"length must satisfy 1 <= min <= max, got {length!r}")
    if lo > n:
        raise InputError(f"the shortest gap ({lo} frames) is longer than the take ({n} frames)")
    return lo, min(hi, n)


def _gaps(
    X: ArrayLike,
    n_gaps: int,
    length: Any,
    joints: Sequence[int] | None,
    seed: int,
    whole_frames: float,
    edges: float,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], list[dict[str, Any]]]:
    A = _poses(X, finite=False)
    nj = _joint_count(A)
    n = A.shape[0]
    if isinstance(n_gaps, bool) or not isinstance(n_gaps, (int, np.integer)) or n_gaps < 0:
        raise InputError(f"n_gaps must be an integer >= 0, got {n_gaps!r}")
    lo, hi = _gap_length(length, n)
    J = _joints(joints, nj)
    pw, pe = _fraction("whole_frames", whole_frames), _fraction("edges", edges)
    rng = np.random.default_rng(_seed(seed))
    # per joint: frames already missing, widened by one frame so runs stay apart
    busy = np.zeros((n, nj), dtype=bool)
    events: list[dict[str, Any]] = []
    for g in range(int(n_gaps)):
        for _ in range(1000):
            L = int(rng.integers(lo, hi + 1))
            whole = bool(rng.random() < pw)
            where = rng.random()
            if where < pe / 2:
                start = 0
            elif where < pe:
                start = n - L
            else:
                start = int(rng.integers(0, n - L + 1))
            js = np.arange(nj) if whole else J[[int(rng.integers(0, len(J)))]]
            a, b = max(start - 1, 0), min(start + L + 1, n)
            if not busy[a:b][:, js].any():
                break
        else:
            raise InputError(
                f"cannot place gap {g + 1} of {n_gaps}: the take ({n} frames, {len(J)} joints) "
                f"has no room left for a separate gap of {lo}-{hi} frames; ask for fewer or "
                "shorter gaps"
            )
        busy[start : start + L, js] = True
        events.append({"joints": [int(j) for j in js], "start": start, "length": L})
    mask = np.repeat(busy, 3, axis=1)
    A[mask] = np.nan
    return A, mask, events


def add_gaps(
    X: ArrayLike,
    n_gaps: int,
    length: int | tuple[int, int] = (5, 120),
    joints: Sequence[int] | None = None,
    seed: int = 0,
    *,
    whole_frames: float = 0.0,
    edges: float = 0.1,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Missing data: ``n_gaps`` runs of frames where a joint (or every joint) is NaN.

    Each gap draws its length uniformly from ``length`` (inclusive; an integer is a fixed
    length), one joint from ``joints`` (or, with probability ``whole_frames``, every joint:
    whole frames missing), and its start: with probability ``edges`` the take's first or last
    frame (half each), else uniform over the positions where it fits. Gaps on the same joint
    never overlap or touch (a gap is re-drawn until it fits; an error when there is no room),
    so every run of NaN in a joint is one gap and its length is within ``length``.

    Parameters
    ----------
    X : array (frames, values), values a multiple of 3
    n_gaps : int
    length : int or (int, int)
        Gap length in frames, or its (min, max).
    joints : sequence of int or None
        Joint indices (3-blocks) that may lose data; None: all.
    seed : int
    whole_frames : float
        Probability that a gap removes every joint (keyword only).
    edges : float
        Probability that a gap starts at the first or ends at the last frame (keyword only).

    Returns
    -------
    Xn : ndarray
        ``X`` with NaN in the gaps.
    mask : ndarray of bool
        True where missing (``mask == isnan(Xn)``).

    Examples
    --------
    >>> import numpy as np
    >>> Xn, mask = add_gaps(np.ones((50, 6)), 2, length=(5, 10), joints=[1], seed=0)
    >>> bool(mask[:, :3].any()), bool(mask[:, 3:].any())
    (False, True)
    """
    A, mask, _ = _gaps(X, n_gaps, length, joints, seed, whole_frames, edges)
    return A, mask


# --------------------------------------------------------------------------- spikes
def _spikes(
    X: ArrayLike,
    rate: float,
    magnitude: float,
    swaps: float,
    seed: int,
    joints_per_frame: int,
    scale: float | str,
    joints: Sequence[int] | None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], list[dict[str, Any]]]:
    A = _poses(X)
    nj = _joint_count(A)
    n = A.shape[0]
    r = _fraction("rate", rate)
    m = _nonneg("magnitude", magnitude)
    sw = _fraction("swaps", swaps)
    J = _joints(joints, nj)
    if (
        isinstance(joints_per_frame, bool)
        or not isinstance(joints_per_frame, (int, np.integer))
        or not 1 <= joints_per_frame <= len(J)
    ):
        raise InputError(
            f"joints_per_frame must be an integer from 1 to {len(J)} (the joints that may "
            f"spike), got {joints_per_frame!r}"
        )
    if isinstance(scale, str):
        if scale != "sd":
            raise InputError(f"scale must be a number or 'sd', got {scale!r}")
        unit = float(A.std(axis=0).mean())
    else:
        unit = _nonneg("scale", scale)
    rng = np.random.default_rng(_seed(seed))
    n_frames = int(round(r * n))
    frames = np.sort(rng.choice(n, size=n_frames, replace=False))
    clean = A.copy()
    blocks = clean.reshape(n, nj, 3)
    out = A.reshape(n, nj, 3)
    mask = np.zeros((n, nj), dtype=bool)
    events: list[dict[str, Any]] = []
    for f in frames:
        for j in rng.choice(J, size=int(joints_per_frame), replace=False):
            src = None
            if rng.random() < sw:
                # another joint whose vector differs from this one's in this frame
                other = [k for k in range(nj) if k != j and np.any(blocks[f, k] != blocks[f, j])]
                if other:
                    src = int(other[int(rng.integers(0, len(other)))])
            if src is None:
                out[f, j] = blocks[f, j] + m * unit * rng.choice((-1.0, 1.0), size=3)
            else:
                out[f, j] = blocks[f, src]
            mask[f, j] = True
            events.append({"frame": int(f), "joint": int(j), "swap_from": src})
    return out.reshape(n, -1), np.repeat(mask, 3, axis=1), events


def add_spikes(
    X: ArrayLike,
    rate: float,
    magnitude: float,
    swaps: float = 0.0,
    seed: int = 0,
    *,
    joints_per_frame: int = 1,
    scale: float | str = 1.0,
    joints: Sequence[int] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Outliers: ``round(rate * frames)`` frames, each with ``joints_per_frame`` joints spiked.

    A spiked joint's three coordinates each move by ``± magnitude × scale`` (independent
    random signs), so the displacement's length is ``sqrt(3) × magnitude × scale``. ``scale``
    is the unit of ``magnitude``: a number (default 1.0: ``magnitude`` is absolute, in the
    poses' units; pass the noise std to have ``magnitude`` in multiples of it) or ``"sd"``
    (the mean per-coordinate standard deviation of ``X``). A fraction ``swaps`` of the spikes
    are swaps instead: the joint takes another joint's vector of the same frame (a marker
    jumping to another marker's place; in the pose vector, whose blocks are parent-relative
    segments, this is the other joint's segment vector). Frames are drawn without
    replacement, joints within a frame too.

    Parameters
    ----------
    X : array (frames, values), values a multiple of 3
    rate : float
        Fraction of frames with spikes, in [0, 1].
    magnitude : float
        Size of a spike per coordinate, in units of ``scale``.
    swaps : float
        Fraction of spikes that are swaps, in [0, 1].
    seed : int
    joints_per_frame, scale, joints :
        Keyword only: spiked joints per spiked frame (default 1), the unit of ``magnitude``,
        and the joints (3-block indices) that may spike (None: all).

    Returns
    -------
    Xn : ndarray
    mask : ndarray of bool
        True on the three coordinates of every spiked joint.

    Examples
    --------
    >>> import numpy as np
    >>> Xn, mask = add_spikes(np.zeros((100, 6)), rate=0.1, magnitude=3.0, seed=0)
    >>> int(mask.any(axis=1).sum()), sorted(set(np.abs(Xn[mask]).tolist()))
    (10, [3.0])
    """
    A, mask, _ = _spikes(X, rate, magnitude, swaps, seed, joints_per_frame, scale, joints)
    return A, mask


# --------------------------------------------------------------------------- by name
def apply(model: str, X: ArrayLike, seed: int = 0, **params: Any) -> NoiseRecord:
    """Run noise model ``model`` (one of :data:`MODELS`) with ``params`` and record it.

    ``gaussian``: ``std``; ``ar1``: ``std``, ``rho``; ``gaps``: ``n_gaps``, ``length``,
    ``joints``, ``whole_frames``, ``edges``; ``spikes``: ``rate``, ``magnitude``, ``swaps``,
    ``joints_per_frame``, ``scale``, ``joints`` (as the functions; missing ones take the
    functions' defaults).

    Examples
    --------
    >>> import numpy as np
    >>> r = apply("gaps", np.zeros((100, 6)), seed=2, n_gaps=2, length=(5, 8))
    >>> len(r.events), bool(np.array_equal(np.isnan(r.poses), r.mask))
    (2, True)
    """
    s = _seed(seed)
    A = _poses(X, finite=model == "spikes")
    known = {
        "gaussian": ("std",),
        "ar1": ("std", "rho"),
        "gaps": ("n_gaps", "length", "joints", "whole_frames", "edges"),
        "spikes": ("rate", "magnitude", "swaps", "joints_per_frame", "scale", "joints"),
    }
    if model not in known:
        raise InputError(f"unknown noise model {model!r}; use one of {', '.join(MODELS)}")
    extra = sorted(set(params) - set(known[model]))
    if extra:
        raise InputError(
            f"noise model {model!r} has no parameter {extra[0]!r} (it takes "
            f"{', '.join(known[model])})"
        )
    events: list[dict[str, Any]] = []
    if model == "gaussian":
        p = {"std": params.get("std", 0.0)}
        Xn = add_gaussian(A, p["std"], s)
        mask = np.ones(A.shape, dtype=bool)
    elif model == "ar1":
        p = {"std": params.get("std", 0.0), "rho": params.get("rho", 0.0)}
        Xn = add_ar1(A, p["std"], p["rho"], s)
        mask = np.ones(A.shape, dtype=bool)
    elif model == "gaps":
        p = {
            "n_gaps": params.get("n_gaps", 1),
            "length": params.get("length", (5, 120)),
            "joints": params.get("joints"),
            "whole_frames": params.get("whole_frames", 0.0),
            "edges": params.get("edges", 0.1),
        }
        Xn, mask, events = _gaps(
            A, p["n_gaps"], p["length"], p["joints"], s, p["whole_frames"], p["edges"]
        )
    else:
        p = {
            "rate": params.get("rate", 0.02),
            "magnitude": params.get("magnitude", 1.0),
            "swaps": params.get("swaps", 0.0),
            "joints_per_frame": params.get("joints_per_frame", 1),
            "scale": params.get("scale", 1.0),
            "joints": params.get("joints"),
        }
        Xn, mask, events = _spikes(
            A,
            p["rate"],
            p["magnitude"],
            p["swaps"],
            s,
            p["joints_per_frame"],
            p["scale"],
            p["joints"],
        )
    if p.get("joints") is None:
        p.pop("joints", None)
    return NoiseRecord(Xn, mask, model, p, s, events)
