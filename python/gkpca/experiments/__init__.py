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

The package: :mod:`~gkpca.experiments.protocol` (settings, trials, tuning, the experiments),
:mod:`~gkpca.experiments.feature_noise` (Figure 3 top),
:mod:`~gkpca.experiments.comparison` (pre-images, windows and scikit-learn's KernelPCA),
:mod:`~gkpca.experiments.report` (checks, CSV, markdown) and
:mod:`~gkpca.experiments.plots` (figures); :func:`run` ties them together.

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

import os
import time
from pathlib import Path
from typing import Any

from .._fsutil import write_atomic
from ..exceptions import InputError
from .comparison import _comparison, _params_text, _SklearnKPCA
from .feature_noise import feature_noise_preimage
from .plots import _plots
from .protocol import (
    CMU_FILES,
    CSV_COLUMNS,
    QUICK,
    Config,
    Report,
    Trial,
    _derive,
    _describe,
    _figure2,
    _figure3_cost,
    _figure3_feature,
    _fraction_sweep,
    _Log,
    _stride,
    _tune_all,
    cmu_trials,
    procedural_trials,
)
from .report import _checks, _csv, _markdown

# private names other gkpca modules use (gkpca.evaluation): kept importable from here
_SHARED = (_Log, _SklearnKPCA, _derive, _describe, _params_text, _stride, _tune_all, CSV_COLUMNS)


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


def run(
    out_dir: str | os.PathLike[str],
    data_dir: str | os.PathLike[str] | None = None,
    config: Config = Config(),  # noqa: B008 (a frozen dataclass)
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
        if config.compare_methods:
            log(f"{trial.motion}: method comparison (pre-images, windows, scikit-learn)")
            rows_cmp, note = _comparison(trial, config, log, mi)
            rows += rows_cmp
            extra["comparison_note"] = note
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
