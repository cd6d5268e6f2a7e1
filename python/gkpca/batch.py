"""De-noise many motion files at once: on one machine (``jobs`` processes) or on a Dask cluster.

:func:`denoise_files` takes files, folders and glob patterns (``"takes/**/*.bvh"``; BVH, and
AMC with its ASF), writes one de-noised BVH per input under ``outdir`` keeping the folder
structure, and records every finished file in a journal, ``outdir/.gkpca-denoise.jsonl``: a
file counts as done when its output exists *and* the journal has a line for it made from the
same input (size and modification time), the same model (SHA-256 of the model file) and the
same options. Done files are skipped unless ``force``. Outputs are written atomically (a
temporary file renamed onto the target), so a killed run never leaves a partial output (a
worker killed while writing leaves its temporary file, which the run removes once every writer
has finished), and an input file is never overwritten. A bad file does not stop the run: it is
reported in the result, the summary table (``outdir/summary.csv``) and, on the command line,
at the end with a non-zero exit status.

With a Dask ``client`` (``pip install gkpca[dask]``) the model file is scattered to the
workers once, every file is one task, the workers read the input and write the output (so
``outdir`` must be on a file system the workers share), and a worker that dies only loses its
running tasks, which the scheduler re-runs elsewhere (Dask's own retries); the journal makes a
re-run task skip a file whose output was already recorded.

The per-file work is :func:`denoise_file`; ``gkpca denoise IN -m MODEL -o OUT.bvh`` calls it
directly.
"""

from __future__ import annotations

import csv
import glob
import hashlib
import io
import json
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from ._progress import Progress

__all__ = ["FileResult", "BatchResult", "denoise_file", "denoise_files", "expand_inputs"]

MOTION_SUFFIXES = (".bvh", ".amc")
JOURNAL = ".gkpca-denoise.jsonl"
SUMMARY = "summary.csv"
SUMMARY_COLUMNS = (
    "input",
    "output",
    "status",
    "frames",
    "noise_std",
    "n_fallback",
    "n_filled",
    "seconds",
    "error",
)
_GLOB_CHARS = set("*?[")


@dataclass
class FileResult:
    """What happened to one input file.

    Attributes
    ----------
    input, output : str
    status : {"ok", "skipped", "error"}
        ``skipped``: already de-noised by an earlier run with the same model and options.
    frames : int or None
    noise_std : float or None
        The de-noiser's noise estimate (mean over coordinates), when it makes one.
    n_fallback : int or None
        Frames that fell back (estimators that report it).
    n_filled : int or None
        Frames that were filled in (estimators that report it).
    seconds : float
        Wall time of this file (load, de-noise, write).
    error : str
        The error message of a failed file ("" otherwise).
    """

    input: str
    output: str
    status: str
    frames: int | None = None
    noise_std: float | None = None
    n_fallback: int | None = None
    n_filled: int | None = None
    seconds: float = 0.0
    error: str = ""


@dataclass
class BatchResult:
    """The result of :func:`denoise_files`: one :class:`FileResult` per input, in input order.

    Attributes
    ----------
    files : list of FileResult
    summary : Path or None
        The summary CSV written.
    seconds : float
        Wall time of the whole run.
    """

    files: list[FileResult] = field(default_factory=list)
    summary: Path | None = None
    seconds: float = 0.0

    @property
    def failed(self) -> list[FileResult]:
        """The files that failed."""
        return [f for f in self.files if f.status == "error"]

    @property
    def frames(self) -> int:
        """Frames de-noised in this run (skipped files not counted)."""
        return sum(f.frames or 0 for f in self.files if f.status == "ok")


# --------------------------------------------------------------------------- inputs
@dataclass(frozen=True)
class Task:
    """One file to de-noise: input, output and the options the journal compares."""

    input: str
    output: str
    asf: str | None = None
    drop_reference_frame: Any = "auto"
    twist: str = "original"
    check_skeleton: bool = True
    joint_map: tuple[tuple[str, str], ...] = ()
    robust: bool = False
    error: str = ""


def _is_motion(p: Path) -> bool:
    return p.suffix.lower() in MOTION_SUFFIXES


def _inside(p: Path, folder: Path | None) -> bool:
    if folder is None:
        return False
    try:
        p.resolve().relative_to(folder)
        return True
    except ValueError:
        return False


def _below(folder: Path | None, top: Path) -> Path | None:
    """``folder`` if it lies strictly inside ``top`` (an output folder within the input tree,
    whose files are outputs, not inputs), else ``None``."""
    if folder is None:
        return None
    t = top.resolve()
    return folder if folder != t and _inside(folder, t) else None


def expand_inputs(
    inputs: Iterable[str | os.PathLike[str]], exclude: str | os.PathLike[str] | None = None
) -> list[tuple[Path, Path]]:
    """Expand files, folders (searched recursively for ``.bvh`` and ``.amc``) and glob
    patterns (``**`` matches any depth) into ``(file, base)`` pairs, ``base`` being the folder
    the file's output path is taken relative to. Files under ``exclude`` (the output folder),
    when it lies inside a folder searched, are left out; duplicates are dropped, the first
    kept.

    Raises
    ------
    FileNotFoundError
        An input that is neither a file, a folder nor a pattern matching a motion file.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> (d / "a").mkdir(); (d / "a" / "x.bvh").write_text(""); (d / "y.amc").write_text("")
    0
    0
    >>> [(str(f.relative_to(d)), str(b.relative_to(d))) for f, b in expand_inputs([d])]
    [('a/x.bvh', '.'), ('y.amc', '.')]
    >>> [str(f.relative_to(d)) for f, _ in expand_inputs([str(d / "**" / "*.bvh")])]
    ['a/x.bvh']
    """
    ex = Path(exclude).resolve() if exclude is not None else None
    out: list[tuple[Path, Path]] = []
    seen: set[Path] = set()

    def add(f: Path, base: Path) -> None:
        key = f.resolve()
        if key not in seen:
            seen.add(key)
            out.append((f, base))

    for item in inputs:
        text = os.fspath(item)
        p = Path(text)
        if p.is_dir():
            skip = _below(ex, p)
            for f in sorted(q for q in p.rglob("*") if q.is_file() and _is_motion(q)):
                if not _inside(f, skip):
                    add(f, p)
        elif p.is_file():
            add(p, p.parent)
        elif _GLOB_CHARS & set(text):
            parts = p.parts
            k = next(i for i, part in enumerate(parts) if _GLOB_CHARS & set(part))
            base = Path(*parts[:k]) if k else Path(".")
            hits = sorted(Path(h) for h in glob.glob(text, recursive=True) if Path(h).is_file())
            skip = _below(ex, base)
            hits = [h for h in hits if _is_motion(h) and not _inside(h, skip)]
            if not hits:
                raise FileNotFoundError(f"{text}: the pattern matches no .bvh or .amc file")
            for h in hits:
                add(h, base)
        else:
            raise FileNotFoundError(f"{text}: no such file or folder")
    return out


def plan(
    inputs: Iterable[str | os.PathLike[str]],
    outdir: str | os.PathLike[str],
    *,
    asf: str | None = None,
    drop_reference_frame: Any = "auto",
    twist: str = "original",
    check_skeleton: bool = True,
    joint_map: dict[str, str] | None = None,
    robust: bool = False,
) -> list[Task]:
    """The tasks of a batch: each input's output is ``outdir / (its path below its base)``
    with the suffix ``.bvh``; an AMC whose BVH name another input already takes gets
    ``<name>.amc.bvh``. Inputs that would overwrite an input, or collide, become error tasks.
    """
    out_root = Path(outdir)
    pairs = expand_inputs(inputs, exclude=out_root)
    inputs_resolved = {f.resolve() for f, _ in pairs}
    tasks: list[Task] = []
    taken: dict[Path, str] = {}
    wanted = [(f, out_root / f.relative_to(base).with_suffix(".bvh")) for f, base in pairs]
    # BVH inputs first claim their names, so the rule does not depend on the input order.
    for f, o in wanted:
        if f.suffix.lower() == ".bvh":
            taken.setdefault(o.resolve(), str(f))
    for f, o in wanted:
        if f.suffix.lower() == ".amc" and o.resolve() in taken:
            o = o.with_name(f.name + ".bvh")
        err = ""
        owner = taken.setdefault(o.resolve(), str(f))
        if o.resolve() in inputs_resolved:
            err = f"refusing to overwrite the input file {o}"
        elif owner != str(f):
            err = f"output {o} is also the output of {owner}"
        tasks.append(
            Task(
                input=str(f),
                output=str(o),
                asf=asf,
                drop_reference_frame=drop_reference_frame,
                twist=twist,
                check_skeleton=check_skeleton,
                joint_map=tuple(sorted((joint_map or {}).items())),
                robust=robust,
                error=err,
            )
        )
    return tasks


# --------------------------------------------------------------------------- journal
def _input_signature(path: str) -> dict[str, Any]:
    st = os.stat(path)
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns}


def _task_key(task: Task, model_sha: str) -> dict[str, Any]:
    return {
        "input": str(Path(task.input).resolve()),
        "model": model_sha,
        "asf": task.asf,
        "drop_reference_frame": task.drop_reference_frame,
        "twist": task.twist,
        "check_skeleton": task.check_skeleton,
        "joint_map": [list(p) for p in task.joint_map],
        "robust": task.robust,
        **_input_signature(task.input),
    }


def _journal_path(outdir: str | os.PathLike[str]) -> Path:
    return Path(outdir) / JOURNAL


def read_journal(outdir: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """The journal's last record for each output (key: the resolved output path); lines that
    do not parse (a run killed mid-line) are ignored."""
    path = _journal_path(outdir)
    records: dict[str, dict[str, Any]] = {}
    if not path.is_file():
        return records
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            rec = json.loads(line)
            records[str(rec["output"])] = rec
        except (ValueError, KeyError, TypeError):
            continue
    return records


def _append_journal(outdir: str | os.PathLike[str], record: dict[str, Any]) -> None:
    """Append one JSON line with a single ``write`` on an ``O_APPEND`` descriptor (whole lines
    from concurrent writers on one machine)."""
    line = (json.dumps(record, sort_keys=True) + "\n").encode("utf-8")
    fd = os.open(_journal_path(outdir), os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        os.write(fd, line)
        os.fsync(fd)
    finally:
        os.close(fd)


def _done_before(task: Task, model_sha: str, journal: dict[str, dict[str, Any]]) -> Any:
    out = str(Path(task.output).resolve())
    rec = journal.get(out)
    if rec is None or not Path(out).is_file():
        return None
    try:
        if rec.get("key") != _task_key(task, model_sha):
            return None
    except OSError:
        return None
    return rec


# --------------------------------------------------------------------------- one file
def _info_values(est: Any) -> tuple[float | None, int | None, int | None]:
    info = getattr(est, "denoise_info_", None)
    noise = getattr(info, "noise_std", None)
    noise_v = None
    if noise is not None:
        arr = np.asarray(noise, dtype=float)
        if arr.size and np.all(np.isfinite(arr)):
            noise_v = float(np.mean(arr))
    fb = getattr(info, "n_fallback", None)
    filled = getattr(info, "n_filled", None)
    return noise_v, None if fb is None else int(fb), None if filled is None else int(filled)


def _masks(info: Any, shape: tuple[int, ...]) -> dict[str, Any]:
    """The filled and flagged masks of a de-noiser's ``denoise_info_`` (where it has them)."""
    out: dict[str, Any] = {"mask": np.zeros(shape, dtype=bool)}
    for key, attr in (("mask", "filled"), ("outliers", "outliers")):
        m = getattr(info, attr, None)
        if m is not None and np.shape(m) == tuple(shape):
            out[key] = np.asarray(m, dtype=bool)
    return out


def save_motion(motion: Any, out: str | os.PathLike[str]) -> None:
    """Write ``motion`` atomically as its suffix says: BVH (with a dropped reference frame put
    back, so the file has the input's frame count), or the pose matrix as ``.npy`` / ``.csv``.

    Examples
    --------
    >>> import tempfile, pathlib, numpy as np
    >>> from gkpca.mocap import procedural
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> walk = procedural.walking(n_frames=5, seed=0)
    >>> save_motion(walk, d / "w.npy")
    >>> np.load(d / "w.npy").shape == walk.poses.shape
    True
    """
    from ._fsutil import save_atomic, write_atomic

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix == ".bvh":
        motion.with_reference_frame().save(out)
    elif suffix == ".npy":
        poses = np.asarray(motion.poses, dtype=np.float64)
        save_atomic(lambda p: np.save(p, poses, allow_pickle=False), out)
    elif suffix == ".npz":
        from .mocap.npz import PoseTake, save_npz

        if isinstance(motion, PoseTake):
            motion.save(out)
        else:
            names = motion.skeleton.names
            save_npz(
                out,
                motion.poses,
                frame_time=motion.frame_time,
                joint_names=[names[i] for i in motion.pose_nodes],
                columns=motion.pose_columns,
                meta={"source": motion.name},
            )
    elif suffix == ".csv":
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(motion.pose_columns)
        w.writerows([repr(float(v)) for v in row] for row in motion.poses)
        write_atomic(out, buf.getvalue())
    else:
        raise ValueError(
            f"cannot write {out.name!r}: the output suffix must be .bvh (the motion), .npy or "
            ".csv (the pose matrix, frames x values), or .npz (a take with its mask)"
        )


def denoise_file(
    est: Any,
    input: str | os.PathLike[str],
    output: str | os.PathLike[str],
    *,
    asf: str | None = None,
    drop_reference_frame: Any = "auto",
    twist: str = "original",
    model_name: str = "the model",
    check_skeleton: bool = True,
    joint_map: dict[str, str] | None = None,
    report: Callable[[str], None] | None = None,
    robust: bool = False,
) -> FileResult:
    """De-noise one motion file with a fitted de-noiser and write the result (atomically) as
    its suffix says (:func:`save_motion`). The one owner of the per-file work: ``gkpca
    denoise`` of one file and every task of :func:`denoise_files` run it. Raises on failure
    (:func:`denoise_files` turns that into an error row).

    Parameters
    ----------
    est : a fitted de-noiser (``gkpca.load(MODEL)``)
    input : a BVH file, or an AMC file (with ``asf`` or ``<subject>.asf`` beside it)
    output : the file to write (``.bvh``, ``.npy`` or ``.csv``)
    asf, drop_reference_frame, twist : as in ``mocap.load`` and ``Motion.with_poses``
    model_name : how error messages name the model
    check_skeleton, joint_map : compare the model's stored skeleton (joint names, units) with
        the input's, after renaming the input's joints by ``joint_map``; a mismatch raises
    report : called with each line worth telling a user (the de-noiser's summary, the
        reference frame, skeleton warnings)
    robust : also flag and fill spikes (``denoise(X, robust=True)``, with the file's rig)

    Returns
    -------
    FileResult

    Examples
    --------
    >>> import tempfile, pathlib, gkpca
    >>> from gkpca.mocap import procedural
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> walk = procedural.walking(n_frames=40, seed=0)
    >>> walk.save(d / "walk.bvh")
    >>> est = gkpca.PCADenoiser(n_components=4).fit(walk.poses)
    >>> r = denoise_file(est, d / "walk.bvh", d / "clean.bvh")
    >>> r.status, r.frames
    ('ok', 40)
    """
    from . import mocap

    t0 = time.perf_counter()
    say = report or (lambda _line: None)
    src, dst = Path(input), Path(output)
    if dst.exists() and dst.resolve() == src.resolve():
        raise ValueError(f"refusing to overwrite the input file {src}")
    if src.suffix.lower() == ".npz":
        return _denoise_take(est, src, dst, model_name=model_name, report=say, t0=t0, robust=robust)
    motion = mocap.load(src, skeleton=asf, drop_reference_frame=drop_reference_frame)
    X = motion.poses
    _check_width(est, X, model_name, src, "a different skeleton?")
    order = None
    if check_skeleton:
        from ._skeleton_check import match_skeleton

        order, notes = match_skeleton(
            getattr(est, "motion_info_", None), motion, model_name, str(src), joint_map or {}
        )
        for note in notes:
            say(f"warning: {note}")
        if order is not None:
            X = X[:, order]
    if robust:
        from ._skeleton_check import parents_in_order

        Z = est.denoise(X, robust=True, parents=parents_in_order(motion.pose_parents, order))
    else:
        Z = est.denoise(X)
    if order is not None:
        Z = Z[:, np.argsort(order)]
    info = _report_info(est, say, robust)
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.suffix.lower() == ".npz":  # keep the de-noiser's record of what it filled
        from .mocap.npz import take_of

        save_motion(take_of(motion).with_poses(Z, **_masks(info, Z.shape)), dst)
    else:
        save_motion(motion.with_poses(Z, twist=twist), dst)
    say(f"reference frame: {motion.reference_frame_summary()}")
    return _done(est, src, dst, X, t0)


def _check_width(est: Any, X: NDArray[np.float64], model_name: str, src: Path, hint: str) -> None:
    """The pose width the de-noiser was trained on against the file's."""
    expected = getattr(est, "n_features_in_", X.shape[1])
    if expected != X.shape[1]:
        raise ValueError(
            f"{model_name} was trained on {expected}-value poses, {src} gives {X.shape[1]} ({hint})"
        )


def _report_info(est: Any, say: Callable[[str], None], robust: bool = False) -> Any:
    """Say what the last ``denoise`` did (its summary, then the values filled and the spikes
    flagged, even none when ``robust``); returns its ``denoise_info_``."""
    from ._missing import gap_line

    info = getattr(est, "denoise_info_", None)
    said = info.summary() if hasattr(info, "summary") else ""
    if said:
        say(said)
    if (gap := gap_line(info, always=robust)) and gap != said:  # a GapInfo says it already
        say(gap)
    return info


def _done(
    est: Any, src: Path, dst: Path, X: NDArray[np.float64], t0: float, count_gaps: bool = False
) -> FileResult:
    """The ``ok`` result of one file, with what the de-noiser reports; ``count_gaps``: a
    de-noiser that reports no ``n_filled`` gets the frames holding a NaN."""
    noise, fb, filled = _info_values(est)
    if filled is None and count_gaps:
        filled = int(np.isnan(X).any(axis=1).sum())
    return FileResult(
        input=str(src),
        output=str(dst),
        status="ok",
        frames=int(X.shape[0]),
        noise_std=noise,
        n_fallback=fb,
        n_filled=filled,
        seconds=time.perf_counter() - t0,
    )


def _skipped(rec: dict[str, Any], t0: float) -> FileResult:
    """The result of a file the journal records as done."""
    r = FileResult(**{k: rec["result"][k] for k in asdict(FileResult("", "", ""))})
    r.status, r.seconds = "skipped", time.perf_counter() - t0
    return r


def _run_task(task: Task, est: Any, model_sha: str, outdir: str, force: bool) -> FileResult:
    """The per-file work of a batch: skip a recorded file, else de-noise it, journal it;
    every failure becomes an error result (never an exception)."""
    t0 = time.perf_counter()
    if task.error:
        return FileResult(task.input, task.output, "error", error=task.error)
    try:
        # The caller skipped what the journal recorded before the run; an output that exists
        # now was written since (a task re-run after its worker died) or is stale.
        if not force and Path(task.output).exists():
            rec = _done_before(task, model_sha, read_journal(outdir))
            if rec is not None:
                return _skipped(rec, t0)
        key = _task_key(task, model_sha)
        r = denoise_file(
            est,
            task.input,
            task.output,
            asf=task.asf,
            drop_reference_frame=task.drop_reference_frame,
            twist=task.twist,
            check_skeleton=task.check_skeleton,
            joint_map=dict(task.joint_map),
            robust=task.robust,
        )
        _append_journal(
            outdir,
            {
                "output": str(Path(task.output).resolve()),
                "key": key,
                "result": asdict(r),
                "pid": os.getpid(),
                "time": time.time(),
            },
        )
        return r
    except Exception as exc:  # a bad file: reported, the batch goes on
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if isinstance(exc, OSError) and exc.filename and str(exc.filename) not in msg:
            msg = f"{exc.filename}: {msg}"
        return FileResult(
            task.input,
            task.output,
            "error",
            seconds=time.perf_counter() - t0,
            error=f"{type(exc).__name__}: {msg}" if isinstance(exc, MemoryError) else msg,
        )


# --------------------------------------------------------------------------- workers
_MODELS: dict[str, Any] = {}


def _model_from_blob(blob: bytes, sha: str) -> Any:
    """The estimator of a model file's bytes, loaded once per process."""
    est = _MODELS.get(sha)
    if est is None:
        from ._io import loads

        _MODELS.clear()
        est = _MODELS[sha] = loads(blob, source=f"model {sha[:12]}")
    return est


def _pool_init(blob: bytes, sha: str, threads: int) -> None:
    os.environ.setdefault("RAYON_NUM_THREADS", str(threads))
    _model_from_blob(blob, sha)


def _pool_task(task: Task, sha: str, outdir: str, force: bool) -> FileResult:
    return _run_task(task, _MODELS[sha], sha, outdir, force)


def _dask_task(task: Task, blob: bytes, sha: str, outdir: str, force: bool) -> FileResult:
    return _run_task(task, _model_from_blob(blob, sha), sha, outdir, force)


# --------------------------------------------------------------------------- progress
class _BatchProgress:
    """One bar for the whole run: files, frames, ETA (from the input sizes)."""

    def __init__(self, tasks: Sequence[Task], stream: IO[str] | None, enabled: bool) -> None:
        self.bar = Progress(len(tasks), "de-noising", stream=stream, enabled=enabled)
        self.sizes = {t.input: _size(t.input) for t in tasks}
        self.total_bytes = max(sum(self.sizes.values()), 1)
        self.done_bytes = 0
        self.frames = 0
        self.failed = 0

    def __enter__(self) -> _BatchProgress:
        self.bar.__enter__()
        return self

    def advance(self, r: FileResult) -> None:
        self.done_bytes += self.sizes.get(r.input, 0)
        if r.status == "ok":
            self.frames += r.frames or 0
        self.failed += r.status == "error"
        self.bar.done = min(self.bar.total, self.bar.done + 1)
        self.draw()

    def draw(self) -> None:
        b = self.bar
        if not b.live:
            return
        elapsed = time.perf_counter() - b.start
        frac = self.done_bytes / self.total_bytes
        eta = f"{elapsed * (1 - frac) / frac:.0f} s" if frac > 0 else "?"
        width = 24
        filled = int(width * frac)
        failed = f", {self.failed} failed" if self.failed else ""
        b.stream.write(
            f"\rde-noising [{'#' * filled}{'-' * (width - filled)}] {b.done}/{b.total} files, "
            f"{self.frames} frames{failed}, ETA {eta}  "
        )
        b.stream.flush()

    def __exit__(self, *exc: object) -> None:
        b = self.bar
        if not b.enabled:
            return
        elapsed = time.perf_counter() - b.start
        prefix = "\r" if b.live else ""
        failed = f", {self.failed} failed" if self.failed else ""
        b.stream.write(
            f"{prefix}de-noising: {b.done}/{b.total} files, {self.frames} frames{failed} "
            f"in {elapsed:.2f} s\n"
        )
        b.stream.flush()


def _size(path: str) -> int:
    try:
        return os.path.getsize(path)
    except OSError:
        return 0


# --------------------------------------------------------------------------- the batch
def _default_jobs(n_tasks: int) -> int:
    return max(1, min(os.cpu_count() or 1, n_tasks))


def write_summary(results: Sequence[FileResult], path: str | os.PathLike[str]) -> None:
    """Write the per-file table as CSV (atomically)."""
    from ._fsutil import write_atomic

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SUMMARY_COLUMNS)
    for r in results:
        row = asdict(r)
        w.writerow(
            [
                "" if row[c] is None else (f"{row[c]:.6g}" if isinstance(row[c], float) else row[c])
                for c in SUMMARY_COLUMNS
            ]
        )
    write_atomic(path, buf.getvalue())


def denoise_files(
    inputs: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
    model: str | os.PathLike[str],
    outdir: str | os.PathLike[str],
    jobs: int | None = None,
    force: bool = False,
    client: Any = None,
    *,
    asf: str | None = None,
    drop_reference_frame: Any = "auto",
    twist: str = "original",
    check_skeleton: bool = True,
    joint_map: dict[str, str] | None = None,
    robust: bool = False,
    summary: str | os.PathLike[str] | None = None,
    progress: bool = False,
    stream: IO[str] | None = None,
    on_result: Callable[[FileResult], None] | None = None,
) -> BatchResult:
    """De-noise files, folders and glob patterns with a saved model into ``outdir``.

    Parameters
    ----------
    inputs : path, pattern, or a list of them
        Files (``.bvh``, ``.amc``), folders (searched recursively) and glob patterns
        (``"takes/**/*.bvh"``). Output paths keep the inputs' folder structure below the folder
        (or the pattern's fixed part) they were found in.
    model : path
        A model file (``gkpca fit -o MODEL``, ``est.save``).
    outdir : path
        Created if missing. Holds the outputs, the journal ``.gkpca-denoise.jsonl`` and the
        summary ``summary.csv``.
    jobs : int or None
        Worker processes on this machine (``None``: one per core, at most one per file;
        1: in this process). Ignored with ``client``.
    force : bool
        De-noise files the journal records as done too.
    client : dask.distributed.Client or None
        Run the files as tasks on this Dask cluster.
    asf, drop_reference_frame, twist, check_skeleton, joint_map, robust :
        As in :func:`denoise_file`.
    summary : path or None
        Where to write the summary CSV (default ``outdir/summary.csv``).
    progress : bool
        Show one progress bar (files, frames, ETA) on ``stream`` (default stderr).
    on_result : callable or None
        Called with each :class:`FileResult` as it finishes.

    Returns
    -------
    BatchResult
        ``failed`` lists the files that failed; the others were written (``ok``) or found done
        (``skipped``).

    Examples
    --------
    >>> import tempfile, pathlib, gkpca
    >>> from gkpca.mocap import procedural
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> (d / "takes" / "day1").mkdir(parents=True)
    >>> for s in range(2):
    ...     procedural.walking(n_frames=30, seed=s).save(d / "takes" / "day1" / f"w{s}.bvh")
    >>> gkpca.PCADenoiser(n_components=4).fit(procedural.walking(n_frames=60).poses).save(
    ...     d / "m.gkpca")
    >>> r = denoise_files(d / "takes", d / "m.gkpca", d / "clean", jobs=1)
    >>> [f.status for f in r.files], sorted(p.name for p in (d / "clean" / "day1").iterdir())
    (['ok', 'ok'], ['w0.bvh', 'w1.bvh'])
    >>> [f.status for f in denoise_files(d / "takes", d / "m.gkpca", d / "clean", jobs=1).files]
    ['skipped', 'skipped']
    """
    t_start = time.perf_counter()
    if isinstance(inputs, (str, os.PathLike)):
        inputs = [inputs]
    out_root = Path(outdir)
    if out_root.exists() and not out_root.is_dir():
        raise NotADirectoryError(f"output {out_root} exists and is not a folder")
    model_path = Path(model)
    blob = model_path.read_bytes()
    sha = hashlib.sha256(blob).hexdigest()
    from ._io import loads

    est = loads(blob, source=str(model_path))  # a bad model fails here, before any file
    tasks = plan(
        inputs,
        out_root,
        asf=asf,
        drop_reference_frame=drop_reference_frame,
        twist=twist,
        check_skeleton=check_skeleton,
        joint_map=joint_map,
        robust=robust,
    )
    if not tasks:
        raise FileNotFoundError("no .bvh or .amc file among the inputs")
    out_root.mkdir(parents=True, exist_ok=True)
    results: dict[int, FileResult] = {}
    outdir_s = str(out_root)

    with _BatchProgress(tasks, stream, progress) as bar:

        def finish(i: int, r: FileResult) -> None:
            results[i] = r
            bar.advance(r)
            if on_result is not None:
                on_result(r)

        journal = {} if force else read_journal(out_root)
        todo = []
        for i, t in enumerate(tasks):
            rec = None if force or t.error else _done_before(t, sha, journal)
            if rec is not None:
                finish(i, _skipped(rec, time.perf_counter()))
            else:
                todo.append(i)
        if client is not None:
            _run_dask(client, tasks, todo, blob, sha, outdir_s, force, finish)
        else:
            n_jobs = _default_jobs(len(todo)) if jobs is None else int(jobs)
            if n_jobs < 1:
                raise ValueError(f"jobs must be >= 1, got {jobs}")
            if n_jobs == 1 or len(todo) <= 1:
                for i in todo:
                    finish(i, _run_task(tasks[i], est, sha, outdir_s, force))
            else:
                _run_pool(tasks, todo, blob, sha, outdir_s, force, n_jobs, finish)
    # every writer has finished: a worker killed while writing (SIGKILL, a lost node) left
    # its temporary file beside the output it was writing, which another worker then wrote
    from ._fsutil import remove_leftovers

    remove_leftovers(tasks[i].output for i in todo)
    ordered = [results[i] for i in range(len(tasks))]
    summary_path = Path(summary) if summary is not None else out_root / SUMMARY
    write_summary(ordered, summary_path)
    return BatchResult(ordered, summary_path, time.perf_counter() - t_start)


def _run_pool(
    tasks: Sequence[Task],
    todo: Sequence[int],
    blob: bytes,
    sha: str,
    outdir: str,
    force: bool,
    jobs: int,
    finish: Callable[[int, FileResult], None],
) -> None:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    threads = max(1, (os.cpu_count() or 1) // jobs)
    # A fork server (never a fork of this process, which may hold engine threads) with the
    # package imported once: later pools of this process start their workers by fork from it.
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["gkpca.batch"])
    with ProcessPoolExecutor(
        max_workers=jobs, mp_context=ctx, initializer=_pool_init, initargs=(blob, sha, threads)
    ) as pool:
        # Largest files first: the run ends with small tasks, so the workers finish together.
        order = sorted(todo, key=lambda i: -_size(tasks[i].input))
        futs = {pool.submit(_pool_task, tasks[i], sha, outdir, force): i for i in order}
        for fut in as_completed(futs):
            i = futs[fut]
            t = tasks[i]
            try:
                r = fut.result()
            except BrokenProcessPool as exc:
                r = FileResult(t.input, t.output, "error", error=f"worker process died ({exc})")
            except Exception as exc:  # pragma: no cover - _run_task catches per-file errors
                r = FileResult(t.input, t.output, "error", error=str(exc))
            finish(i, r)


def _run_dask(
    client: Any,
    tasks: Sequence[Task],
    todo: Sequence[int],
    blob: bytes,
    sha: str,
    outdir: str,
    force: bool,
    finish: Callable[[int, FileResult], None],
) -> None:
    try:
        from distributed import as_completed
    except ImportError as exc:  # pragma: no cover - a client implies distributed
        raise ImportError("client= needs Dask: pip install 'gkpca[dask]'") from exc
    import uuid

    blob_f = client.scatter(blob, broadcast=True, hash=False)
    run = uuid.uuid4().hex[:8]
    order = sorted(todo, key=lambda i: -_size(tasks[i].input))
    futs = {}
    for i in order:
        t = tasks[i]
        f = client.submit(
            _dask_task,
            t,
            blob_f,
            sha,
            outdir,
            force,
            key=f"gkpca-denoise-{run}-{i}",
            pure=False,
        )
        futs[f] = i
    for fut in as_completed(list(futs)):
        i = futs[fut]
        t = tasks[i]
        try:
            r = fut.result()
        except Exception as exc:  # a task lost with too many workers (KilledWorker), ...
            r = FileResult(t.input, t.output, "error", error=f"{type(exc).__name__}: {exc}")
        finish(i, r)


def connect(address: str) -> Any:
    """A Dask client of the scheduler at ``address`` (``tcp://host:8786``, or a scheduler
    file path ending in ``.json``)."""
    try:
        from distributed import Client
    except ImportError:
        raise ImportError(
            "--scheduler needs Dask: pip install 'gkpca[dask]' (dask[distributed])"
        ) from None
    if address.endswith(".json"):
        return Client(scheduler_file=address)
    return Client(address)


def print_report(result: BatchResult, stream: IO[str] | None = None) -> None:
    """Print the failed files (one line each) and where the summary is."""
    s = stream if stream is not None else sys.stderr
    n_ok = sum(f.status == "ok" for f in result.files)
    n_skip = sum(f.status == "skipped" for f in result.files)
    print(
        f"{n_ok} de-noised, {n_skip} already done, {len(result.failed)} failed; "
        f"summary: {result.summary}",
        file=s,
    )
    for f in result.failed:
        print(f"gkpca: error: {f.input}: {f.error}", file=s)


def _denoise_take(
    est: Any,
    src: str | os.PathLike[str],
    dst: str | os.PathLike[str],
    *,
    model_name: str = "the model",
    report: Any = None,
    t0: float | None = None,
    robust: bool = False,
) -> Any:
    """De-noise (and fill) an ``.npz`` take with a fitted de-noiser and write ``dst`` (``.npz``
    with the mask of what was filled, or the pose matrix as ``.npy`` / ``.csv``; BVH is
    refused: a take has no skeleton). What :func:`denoise_file` does for ``.npz``
    inputs; returns its :class:`FileResult`."""
    from dataclasses import replace

    from .mocap.npz import load_npz

    t0 = time.perf_counter() if t0 is None else t0
    say = report or (lambda _line: None)
    src, dst = Path(src), Path(dst)
    if dst.suffix.lower() == ".bvh":
        raise ValueError(
            f"cannot write {dst.name!r} from {src.name}: an .npz take has no skeleton to "
            "rebuild BVH on; write .npz, .npy or .csv"
        )
    take = load_npz(src)
    X = take.poses
    _check_width(est, X, model_name, src, "a different skeleton or marker set?")
    Z = np.asarray(est.denoise(X, robust=True) if robust else est.denoise(X), dtype=np.float64)
    if np.isnan(Z).any():
        raise ValueError(f"{model_name} left NaN in the de-noised {src} (it cannot fill gaps)")
    info = _report_info(est, say, robust)
    masks = _masks(info, Z.shape)
    if not masks["mask"].any():
        masks["mask"] = take.mask.copy()  # at least: what was missing is what got filled
    meta = dict(take.meta)
    meta["denoised"] = {"model": model_name, "input": str(src)}
    dst.parent.mkdir(parents=True, exist_ok=True)
    # the output's outliers are the de-noiser's flags (if any), not the input's record
    save_motion(replace(take, outliers=None).with_poses(Z, meta=meta, **masks), dst)
    return _done(est, src, dst, X, t0, count_gaps=True)
