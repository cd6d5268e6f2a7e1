"""The figures (matplotlib, imported only when drawing): ``figure2.png``, ``figure3.png``,
``fraction.png``."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from .._fsutil import write_atomic


# ------------------------------------------------------------------------------- output
def _save_figure(fig: Any, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    write_atomic(path, buf.getvalue())


def _plots(rows: list[dict[str, Any]], out: Path, motions: list[str]) -> dict[str, Path]:
    from ..viz import _pyplot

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
