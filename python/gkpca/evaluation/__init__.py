"""``gkpca evaluate``: the new default against the noisy input, the filters mocap users run
(tuned on the test clip itself), and the seed's models, on real motion (issue 17, item 6).

:func:`run` writes ``results.md`` (protocol, the issue's targets per cell, one table per case
and metric, speed), ``results.csv`` (every row, long form) and ``results.png`` into a folder.
The modules: :mod:`.protocol` (cases, noise, seeds), :mod:`.methods` (what is compared),
:mod:`.report` (metrics, targets, tables), :mod:`.plots` (the figure).

Examples
--------
>>> import tempfile
>>> from gkpca import evaluation
>>> with tempfile.TemporaryDirectory() as d:  # doctest: +SKIP
...     ev = evaluation.run(d, config=evaluation.QUICK)  # procedural motions
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._fsutil import write_atomic
from ..exceptions import InputError
from ..experiments import _Log
from .methods import ModelBank, temporal_outputs
from .plots import plot
from .protocol import (
    QUICK,
    Case,
    Config,
    cases_from_data,
    noisy,
    procedural_cases,
    with_noise_models,
)
from .report import csv_bytes, markdown, measure, targets

__all__ = ["Config", "QUICK", "Evaluation", "run"]


@dataclass
class Evaluation:
    """What :func:`run` measured and wrote.

    Attributes
    ----------
    rows : list of dict
        One per (case, level, method): every metric (the rows of ``results.csv``).
    cells : list of dict
        One per (case, level): the targets' statuses and ratios.
    files : dict of str to Path
    grids : dict
        Per (case, level, tuned filter): the (grid value, MSE) pairs tried.
    notes : list of str
    elapsed : float
    """

    rows: list[dict[str, Any]]
    cells: list[dict[str, Any]]
    files: dict[str, Path]
    grids: dict[tuple[str, float, str], list[tuple[Any, float]]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    elapsed: float = 0.0


def run(
    out_dir: str | os.PathLike[str],
    data_dir: str | os.PathLike[str] | None = None,
    config: Config | None = None,
    *,
    progress: bool = True,
    stream: Any = None,
    command: str = "",
) -> Evaluation:
    """Run the evaluation and write ``results.md``, ``results.csv`` and ``results.png``.

    Parameters
    ----------
    out_dir : path
        Output folder (created).
    data_dir : path or None
        A folder with ``cmu/`` and/or ``bandai/`` (as ``../shared/data``); None: procedural
        motions.
    config : Config or None
        None: ``Config()``, the full run; :data:`QUICK` for tests and smoke runs.
    progress : bool
        Progress lines on ``stream`` (stderr by default).
    command : str
        The command line recorded in ``results.md``.
    """
    if config is None:
        config = Config()
    if not isinstance(config, Config):
        raise InputError(f"config must be a gkpca.evaluation.Config, got {config!r}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"out_dir {out} exists and is not a folder")
    log = _Log(progress, stream if stream is not None else sys.stderr)
    t_start, cpu_start = time.perf_counter(), time.process_time()
    load = [_load()]
    notes: list[str] = []
    cases: list[Case]
    if data_dir is None:
        cases = procedural_cases(config)
        source = "procedural motions (gkpca.mocap.procedural), no real data"
    else:
        cases, notes = cases_from_data(data_dir, config)
        source = f"{Path(data_dir)} (CMU and Bandai-Namco clips)"
    cases = with_noise_models(cases, config)
    notes.append(
        "Information each method gets: the seed's models and scikit-learn's are tuned with "
        "noise at the tested level (told the true level); the test-tuned filters see the clean "
        "test clip; Winter's Butterworth and the RTS smoother see only the noisy clip; the new "
        "default gets nothing but the training motion and the frame rate."
    )
    log(f"data: {source}; {len(cases)} cases")
    out.mkdir(parents=True, exist_ok=True)
    banks: dict[str, ModelBank] = {}
    rows: list[dict[str, Any]] = []
    grids: dict[tuple[str, float, str], list[tuple[Any, float]]] = {}
    speed: dict[str, dict[str, Any]] = {}
    fit_seconds: dict[str, float] = {}
    for ci, case in enumerate(cases):
        key = case.train.key
        if key not in banks:
            log(f"{key}: fitting the models on {case.train.poses.shape[0]} training frames")
            banks[key] = ModelBank(case.train, config, len(banks), log)
            for n in banks[key].notes:
                if n not in notes:
                    notes.append(n)
            for k, v in banks[key].fit_seconds.items():
                fit_seconds[f"{key}: {k}"] = v
        bank = banks[key]
        log(f"{case.name}: de-noising {case.test.shape[0]} frames at {len(config.levels)} levels")
        for li, level in enumerate(config.levels):
            X, std, seed = noisy(case, ci, li, config)
            base = {
                "case": case.name,
                "motion": case.motion,
                "protocol": case.protocol,
                "level": float(level),
                "noise_std": std,
                "seed": seed,
                "n_train": case.train.poses.shape[0],
                "n_test": case.test.shape[0],
                "n_values": case.test.shape[1],
                "fps": case.fps,
            }
            outs: dict[str, Any] = {"noisy": None}
            filt, g = temporal_outputs(X, case.test, case.fps, config)
            outs.update(filt)
            for m, pts in g.items():
                grids[(case.name, float(level), m)] = pts
            outs.update(bank.outputs(X, li))
            for method, o in outs.items():
                if o is not None and o.poses is None:
                    rows.append({**base, **_failed(), "method": method, "error": o.error})
                    note = f"{method} failed on {case.name} at {level:g} × sd: {o.error}"
                    notes.append(note)
                    log(note)
                    continue
                Z = X if o is None else o.poses
                row = {
                    **base,
                    "method": method,
                    **measure(case.test, Z, case.layout, case.fps),
                }
                if o is not None:
                    row["params"] = o.params
                    row["denoise_seconds"] = o.seconds
                    if o.seconds == o.seconds and o.seconds > 0:
                        row["frames_per_second"] = case.test.shape[0] / o.seconds
                    row.update(o.extra)
                rows.append(row)
            if bank.default is not None:
                s = speed.setdefault(
                    key,
                    {
                        "key": key,
                        "train": case.train.label,
                        "fit_cpu": bank.default_fit_cpu,
                        "n_train": case.train.poses.shape[0],
                        "fit_seconds": bank.default_fit_seconds,
                        "frames": 0,
                        "seconds": 0.0,
                        "cpu": 0.0,
                    },
                )
                d = outs[next(m for m in outs if m.startswith("MotionDenoiser"))]
                if d.poses is not None:
                    s["frames"] += case.test.shape[0]
                    s["seconds"] += d.seconds
                    s["cpu"] += d.cpu_seconds
    cells = targets(rows)
    for s in speed.values():
        s["fps"] = s["frames"] / s["seconds"] if s["seconds"] > 0 else float("nan")
        s["fps_cpu"] = s["frames"] / s["cpu"] if s["cpu"] > 0 else float("nan")
    files = {"png": out / "results.png", "csv": out / "results.csv", "md": out / "results.md"}
    log("writing results.png, results.csv, results.md")
    plot(rows, [c.name for c in cases], files["png"])
    write_atomic(files["csv"], csv_bytes(rows))
    elapsed = time.perf_counter() - t_start
    load.append(_load())
    meta = {
        "cpu": time.process_time() - cpu_start,
        "load": f"{load[0]} at the start, {load[1]} at the end",
        "command": command,
        "source": source,
        "elapsed": elapsed,
        "speed": list(speed.values()),
        "fit_seconds": fit_seconds,
        "notes": notes,
    }
    write_atomic(files["md"], markdown(rows, cells, cases, config, meta))
    log(f"done in {elapsed:.0f} s")
    return Evaluation(rows, cells, files, grids, notes, elapsed)


def _failed() -> dict[str, float]:
    nan = float("nan")
    keys = ("mse", "mpjpe", "mpjpe_mm", "accel_error", "accel", "clean_accel", "bone_error")
    return dict.fromkeys(keys, nan)


def _load() -> str:
    try:
        return "/".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:  # pragma: no cover - not on every platform
        return "?"


def cli_run(args: Any) -> int:
    """``gkpca evaluate``: run with the parsed arguments, print the path of results.md."""
    from dataclasses import replace

    if args.data is not None and not Path(args.data).is_dir():
        raise InputError(f"--data {args.data} is not a folder")
    config = replace(QUICK if args.quick else Config(), seed=args.seed)
    cmd = "gkpca evaluate" + (f" --data {args.data}" if args.data else "")
    cmd += f" --out {args.out}" + (f" --seed {args.seed}" if args.seed else "")
    cmd += " --quick" if args.quick else ""
    ev = run(args.out, args.data, config, progress=not getattr(args, "quiet", False), command=cmd)
    print(ev.files["md"])
    return 0
