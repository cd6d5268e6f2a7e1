"""The evaluation's figure: error against noise level per case, every method."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from .._fsutil import write_atomic
from .methods import DEFAULT, TUNED_FILTERS
from .report import METHOD_ORDER

__all__ = ["plot"]

_STYLE: dict[str, tuple[str, str]] = {
    "noisy": ("black", "--"),
    "Butterworth (Winter)": ("tab:olive", ":"),
    "Butterworth (test-tuned)": ("tab:green", "-"),
    "Savitzky-Golay (test-tuned)": ("tab:cyan", "-"),
    "Gaussian (test-tuned)": ("tab:purple", "-"),
    "RTS smoother": ("tab:brown", ":"),
    "PCA": ("tab:orange", "--"),
    "scikit-learn KernelPCA": ("tab:pink", "--"),
    "KPCA": ("tab:blue", "--"),
    "GKPCA (30%)": ("navy", "-."),
    DEFAULT: ("tab:red", "-"),
}


def plot(rows: list[dict[str, Any]], cases: list[str], path: Path) -> Path:
    """Write a PNG against the noise level, one column per case (log-log axes): pose MSE
    (top), MSE over the best test-tuned filter's (middle; the targets 0.8 and 1.0 dotted) and
    acceleration error over the clean motion's mean acceleration (bottom; the target 2)."""
    from ..viz import _pyplot

    plt = _pyplot()
    from matplotlib.ticker import FormatStrFormatter, NullFormatter

    n = max(1, len(cases))
    fig, axes = plt.subplots(3, n, figsize=((4.2 if n <= 4 else 3.3) * n, 10.6), squeeze=False)
    for j, case in enumerate(cases):
        sub = [r for r in rows if r["case"] == case]
        best = {}
        for r in sub:
            if r["method"] in TUNED_FILTERS:
                lv = float(r["level"])
                best[lv] = min(best.get(lv, np.inf), float(r["mse"]))
        for m in METHOD_ORDER:
            pts = sorted((float(r["level"]), r) for r in sub if r["method"] == m)
            if not pts:
                continue
            x = np.array([p[0] for p in pts])
            colour, ls = _STYLE.get(m, ("k", "-"))
            marker = "o" if m == DEFAULT else ("." if "tuned" in m else "")
            lw = 2.4 if m == DEFAULT else 1.2
            mse = np.array([p[1]["mse"] for p in pts], dtype=float)
            acc = np.array([p[1]["accel_error"] / p[1]["clean_accel"] for p in pts], dtype=float)
            rel = mse / np.array([best.get(v, np.nan) for v in x])
            kw = dict(color=colour, lw=lw, marker=marker, ms=5, label=m)
            axes[0][j].plot(x, mse, ls, **kw)
            axes[1][j].plot(x, rel, ls, **kw)
            axes[2][j].plot(x, acc, ls, **kw)
        axes[0][j].set_title(case, fontsize=10)
        lv = sorted(best)
        bound = [0.8 if v >= 0.1 - 1e-12 else 1.0 for v in lv]
        axes[1][j].plot(lv, bound, color="tab:red", lw=0.8, ls=":", drawstyle="steps-mid")
        axes[2][j].axhline(2.0, color="tab:red", lw=0.8, ls=":")
        labels = (
            "pose MSE per frame",
            "MSE / best test-tuned filter",
            "accel. error / clean accel.",
        )
        levels = sorted({float(r["level"]) for r in sub})
        for i, label in enumerate(labels):
            ax = axes[i][j]
            ax.set_xscale("log")
            ax.set_yscale("log")
            if levels:
                ax.set_xticks(levels)
                ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
                ax.xaxis.set_minor_formatter(NullFormatter())
            ax.grid(alpha=0.3, which="both")
            ax.set_xlabel("noise std (× mean coordinate sd)")
            if j == 0:
                ax.set_ylabel(label)
        axes[1][j].set_ylim(0.2, 10.0)  # the targets' range; far worse methods leave the panel
    handles, names = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=min(6, 3 * n // 2 + 1), fontsize=8)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    write_atomic(path, buf.getvalue())
    return path
