"""Stick-figure pictures of motions: a PNG strip of frames and an animation.

matplotlib is an optional dependency, imported only inside these functions
(with the non-interactive Agg backend). Typical use puts noisy, de-noised
and clean versions of one motion side by side::

    from gkpca import viz
    viz.render([noisy, denoised, clean], "walk.gif", labels=["noisy", "GKPCA", "clean"])
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ._fsutil import save_atomic
from .mocap.rig import joint_side

if TYPE_CHECKING:
    from .mocap import Motion

__all__ = ["plot_strip", "animate", "render", "ffmpeg_available", "project", "plot_errors"]

_COLOURS = {"left": "tab:blue", "right": "tab:red", "centre": "0.15"}


def _pyplot() -> Any:
    try:
        import matplotlib
    except ImportError as exc:  # pragma: no cover - exercised only without matplotlib
        raise ImportError(
            "gkpca.viz needs matplotlib, an optional dependency: pip install matplotlib"
        ) from exc
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def ffmpeg_available() -> bool:
    """Whether an ``ffmpeg`` executable is on ``PATH`` (needed for MP4 output).

    Examples
    --------
    >>> isinstance(ffmpeg_available(), bool)
    True
    """
    return shutil.which("ffmpeg") is not None


def project(motion: Motion, azimuth: float = 35.0, follow: bool = True) -> NDArray[np.float64]:
    """2-D orthographic view of a motion's world positions, shape (n_frames, n_nodes, 2).

    Parameters
    ----------
    motion : Motion
    azimuth : float
        Camera angle in degrees about the vertical (+Y) axis; 0 looks at the
        figure's side (screen right = +Z), 90 from its front.
    follow : bool
        Subtract the body root's horizontal position per frame (camera follows;
        the body root is ``motion.root_node``, e.g. ``Hips`` under a static
        dummy root).

    Returns
    -------
    ndarray

    Examples
    --------
    >>> from gkpca.mocap import procedural
    >>> project(procedural.walking(n_frames=3)).shape
    (3, 38, 2)
    """
    P = np.array(motion.positions)
    r = int(getattr(motion, "root_node", 0))
    P[:, :r] = P[:, r : r + 1]  # static dummies above the body root: drawn at the body root
    if follow:
        P[:, :, [0, 2]] -= P[:, r : r + 1, [0, 2]]
    a = np.radians(azimuth)
    x = P[..., 2] * np.cos(a) - P[..., 0] * np.sin(a)
    return np.stack([x, P[..., 1]], axis=-1)


def _segments(motion: Motion) -> tuple[list[tuple[int, int]], list[str]]:
    sk = motion.skeleton
    pairs, colours = [], []
    for i in range(int(getattr(motion, "root_node", 0)) + 1, sk.n_nodes):
        if np.linalg.norm(sk.offsets[i]) > 0:
            pairs.append((int(sk.parents[i]), i))
            colours.append(_COLOURS[joint_side(sk.names[i])])
    return pairs, colours


def _limits(
    views: Sequence[NDArray[np.float64]],
) -> tuple[tuple[float, float], tuple[float, float]]:
    allp = np.concatenate([v.reshape(-1, 2) for v in views])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2 * 1.08 + 1e-9
    return (centre[0] - half, centre[0] + half), (centre[1] - half, centre[1] + half)


def _check_inputs(motions: Sequence[Motion], labels: Sequence[str] | None) -> list[str]:
    if len(motions) == 0:
        raise ValueError("nothing to draw: no motions given")
    if labels is None:
        labels = [m.name or f"motion {k + 1}" for k, m in enumerate(motions)]
    if len(labels) != len(motions):
        raise ValueError(f"{len(labels)} labels for {len(motions)} motions")
    return list(labels)


def plot_strip(
    motions: Sequence[Motion],
    path: str | os.PathLike[str],
    labels: Sequence[str] | None = None,
    n_columns: int = 6,
    azimuth: float = 35.0,
    dpi: int = 90,
) -> Path:
    """Save a PNG grid: one row per motion, ``n_columns`` evenly spaced frames.

    Parameters
    ----------
    motions : sequence of Motion
        E.g. ``[noisy, denoised, clean]``; frames are sampled at the same
        times (within the shortest motion).
    path : str or os.PathLike
        Output file (any format matplotlib writes; normally ``.png``).
    labels : sequence of str, optional
        Row titles (default: the motions' names).
    n_columns : int
    azimuth : float
        See :func:`project`.
    dpi : int

    Returns
    -------
    pathlib.Path
        The written file.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from gkpca.mocap import procedural
    >>> m = procedural.walking(n_frames=60)
    >>> with tempfile.TemporaryDirectory() as d:
    ...     out = plot_strip([m], pathlib.Path(d) / "strip.png", n_columns=3)
    ...     out.stat().st_size > 0
    True
    """
    plt = _pyplot()
    from matplotlib.collections import LineCollection

    names = _check_inputs(motions, labels)
    n = min(m.n_frames for m in motions)
    cols = max(1, min(int(n_columns), n))
    frames = np.linspace(0, n - 1, cols).round().astype(int)
    views = [project(m, azimuth)[frames] for m in motions]
    xlim, ylim = _limits(views)
    fig, axes = plt.subplots(
        len(motions), cols, figsize=(1.6 * cols, 1.9 * len(motions)), squeeze=False
    )
    try:
        for r, (m, v) in enumerate(zip(motions, views, strict=True)):
            pairs, colours = _segments(m)
            for c, f in enumerate(frames):
                ax = axes[r, c]
                segs = [(v[c, a], v[c, b]) for a, b in pairs]
                ax.add_collection(LineCollection(segs, colors=colours, linewidths=1.6))
                ax.set_xlim(*xlim)
                ax.set_ylim(*ylim)
                ax.set_aspect("equal")
                ax.set_xticks([])
                ax.set_yticks([])
                if r == 0:
                    ax.set_title(f"frame {f}", fontsize=8)
                if c == 0:
                    ax.set_ylabel(names[r], fontsize=9)
        fig.tight_layout()
        out = Path(path)
        save_atomic(lambda p: fig.savefig(p, dpi=dpi, format=out.suffix.lstrip(".") or "png"), out)
    finally:
        plt.close(fig)
    return out


def animate(
    motions: Sequence[Motion],
    path: str | os.PathLike[str],
    labels: Sequence[str] | None = None,
    fps: float = 30.0,
    max_frames: int = 240,
    azimuth: float = 35.0,
    dpi: int = 72,
) -> Path:
    """Save an animation with the motions side by side (``.gif``, or ``.mp4`` with ffmpeg).

    Parameters
    ----------
    motions : sequence of Motion
    path : str or os.PathLike
        ``.gif`` (Pillow, always available with matplotlib) or ``.mp4``
        (needs ``ffmpeg`` on PATH; a clear ``RuntimeError`` otherwise).
    labels : sequence of str, optional
    fps : float
        Playback rate; the motion is subsampled to about this rate.
    max_frames : int
        Cap on animation frames (keeps files small).
    azimuth : float
    dpi : int

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from gkpca.mocap import procedural
    >>> m = procedural.boxing(n_frames=24)
    >>> with tempfile.TemporaryDirectory() as d:
    ...     out = animate([m, m], pathlib.Path(d) / "a.gif", fps=10, max_frames=3)
    ...     out.read_bytes()[:3]
    b'GIF'
    """
    plt = _pyplot()
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter
    from matplotlib.collections import LineCollection

    out = Path(path)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"animation must be .gif or .mp4, got {out.name!r}")
    if suffix == ".mp4" and not ffmpeg_available():
        raise RuntimeError("MP4 output needs ffmpeg on PATH; write a .gif instead")
    names = _check_inputs(motions, labels)
    n = min(m.n_frames for m in motions)
    step = max(1, int(round(motions[0].fps / fps)))
    frames = np.arange(0, n, step)[: max(1, int(max_frames))]
    views = [project(m, azimuth)[frames] for m in motions]
    xlim, ylim = _limits(views)
    fig, axes = plt.subplots(1, len(motions), figsize=(2.6 * len(motions), 3.0), squeeze=False)
    collections = []
    try:
        for k, (m, v) in enumerate(zip(motions, views, strict=True)):
            ax = axes[0, k]
            pairs, colours = _segments(m)
            lc = LineCollection(
                [(v[0, a], v[0, b]) for a, b in pairs], colors=colours, linewidths=2
            )
            ax.add_collection(lc)
            collections.append((lc, pairs, v))
            ax.set_xlim(*xlim)
            ax.set_ylim(*ylim)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(names[k], fontsize=10)
        stamp = fig.text(0.01, 0.01, "", fontsize=7)
        fig.tight_layout()

        def update(j: int) -> list[Any]:
            for lc, pairs, v in collections:
                lc.set_segments([(v[j, a], v[j, b]) for a, b in pairs])
            stamp.set_text(f"frame {frames[j]}")
            return [c[0] for c in collections] + [stamp]

        anim = FuncAnimation(fig, update, frames=len(frames), blit=False)
        rate = max(1, round(fps))
        writer = PillowWriter(fps=rate) if suffix == ".gif" else FFMpegWriter(fps=rate)
        save_atomic(lambda p: anim.save(str(p), writer=writer, dpi=dpi), out)
    finally:
        plt.close(fig)
    return out


def render(
    motions: Sequence[Motion],
    path: str | os.PathLike[str],
    labels: Sequence[str] | None = None,
    **kwargs: Any,
) -> Path:
    """Write a picture chosen by the file suffix: ``.gif``/``.mp4`` animation, else a strip.

    Parameters
    ----------
    motions : sequence of Motion
    path : str or os.PathLike
    labels : sequence of str, optional
    **kwargs
        Passed to :func:`animate` or :func:`plot_strip`.

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from gkpca.mocap import procedural
    >>> with tempfile.TemporaryDirectory() as d:
    ...     render([procedural.walking(n_frames=10)], pathlib.Path(d) / "w.png").suffix
    '.png'
    """
    if Path(path).suffix.lower() in (".gif", ".mp4"):
        return animate(motions, path, labels, **kwargs)
    return plot_strip(motions, path, labels, **kwargs)


# --------------------------------------------------------------------------- error plots
def plot_errors(
    motions: Sequence[Motion],
    reference: Motion,
    path: str | os.PathLike[str],
    labels: Sequence[str] | None = None,
    units: str = "auto",
    dpi: int = 100,
) -> Path:
    """Save a figure of each motion's joint position error against ``reference``.

    Top: the mean error of every joint (grouped bars, one colour per motion);
    bottom: the mean error over joints in every frame (one line per motion).
    Errors are :func:`gkpca.metrics.joint_errors` (root-relative joint
    positions), in millimetres when the unit is known, else in file units.

    Parameters
    ----------
    motions : sequence of Motion
        E.g. ``[noisy, denoised]``, each with the reference's skeleton and frame count.
    reference : Motion
        The clean motion.
    path : str or os.PathLike
        Output picture (``.png``, ``.svg``, ``.pdf``).
    labels : sequence of str, optional
        Legend entries (default: the motions' names).
    units : {"auto", "mm", "file"}
        ``"auto"``: millimetres when ``reference.unit_mm`` is known.
    dpi : int

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> import tempfile, pathlib
    >>> import numpy as np
    >>> from gkpca.mocap import procedural
    >>> clean = procedural.walking(n_frames=40)
    >>> noisy = clean.with_poses(clean.poses + np.random.default_rng(0).normal(0, 0.1, (40, 111)))
    >>> with tempfile.TemporaryDirectory() as d:
    ...     out = plot_errors([noisy], clean, pathlib.Path(d) / "e.png", labels=["noisy"])
    ...     out.read_bytes()[:4]
    b'\\x89PNG'
    """
    from . import metrics

    plt = _pyplot()
    names = _check_inputs(motions, labels)
    if units == "auto":
        units = "mm" if reference.unit_mm is not None else "file"
    if units not in ("mm", "file"):
        raise ValueError(f"units must be 'auto', 'mm' or 'file', got {units!r}")
    errors = []
    for name, m in zip(names, motions, strict=True):
        if m.n_frames != reference.n_frames or m.n_pose_features != reference.n_pose_features:
            raise ValueError(
                f"{name}: {m.n_frames} frames x {m.n_pose_features} pose values, the reference "
                f"has {reference.n_frames} x {reference.n_pose_features}"
            )
        errors.append(
            metrics.joint_errors(m, reference, units=units, unit_mm=reference.unit_mm)  # type: ignore[arg-type]
        )
    nodes = reference.pose_nodes
    keep = [k for k, i in enumerate(nodes) if np.any([e[:, k].max() > 0 for e in errors])]
    if not keep:
        keep = list(range(len(nodes)))
    joint_names = [reference.skeleton.names[nodes[k]] for k in keep]
    unit = "mm" if units == "mm" else "file units"
    t = np.arange(reference.n_frames) * reference.frame_time
    fig, (top, bottom) = plt.subplots(
        2, 1, figsize=(max(7.0, 0.22 * len(keep) + 2.0), 6.5), height_ratios=[1.1, 1.0]
    )
    try:
        width = 0.8 / len(errors)
        x = np.arange(len(keep))
        for k, (name, e) in enumerate(zip(names, errors, strict=True)):
            mean = e[:, keep].mean(axis=0)
            top.bar(x + (k - (len(errors) - 1) / 2) * width, mean, width, label=name)
            bottom.plot(t, e.mean(axis=1), lw=1.2, label=f"{name} (mean {e.mean():.3g} {unit})")
        top.set_xticks(x)
        top.set_xticklabels(joint_names, rotation=90, fontsize=7)
        top.set_ylabel(f"mean error ({unit})")
        top.set_title(f"joint position error against {reference.name or 'the reference'}")
        top.legend(fontsize=8)
        bottom.set_xlabel("time (s)")
        bottom.set_ylabel(f"mean over joints ({unit})")
        bottom.legend(fontsize=8)
        bottom.set_xlim(t[0], t[-1] if len(t) > 1 else t[0] + 1)
        fig.tight_layout()
        out = Path(path)
        save_atomic(lambda p: fig.savefig(p, dpi=dpi, format=out.suffix.lstrip(".") or "png"), out)
    finally:
        plt.close(fig)
    return out
