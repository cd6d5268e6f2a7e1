"""The ``gkpca`` command: fit de-noisers on motion files, de-noise, add noise, draw, demo.

Run ``gkpca --help`` or ``gkpca <command> --help``. Inputs are BVH or AMC
files (an AMC finds its ``<subject>.asf`` beside it, or use ``--asf``), or the
built-in procedural motions ``procedural:walking`` / ``procedural:boxing``
(optionally ``procedural:walking:SEED``). Errors print one line,
``gkpca: error: ...``, and exit with status 1 (2 for usage errors). Outputs are
written atomically and never over an input file.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._progress import Progress

__all__ = ["main", "Progress"]

PROCEDURAL_PREFIX = "procedural:"
DEFAULT_PROCEDURAL_FRAMES = 480


class CommandError(Exception):
    """A user-facing failure, printed as ``gkpca: error: <message>``."""


# --------------------------------------------------------------------------- helpers
def _mocap() -> Any:
    from . import mocap

    return mocap


def _estimators() -> Any:
    try:
        import gkpca
    except ImportError as exc:  # pragma: no cover - only without the built extension
        raise CommandError(
            f"the gkpca estimators are unavailable ({exc}); build the extension"
        ) from exc
    return gkpca


def _load_motion(spec: str, asf: str | None = None, drop: Any = "auto") -> Any:
    mocap = _mocap()
    if spec.startswith(PROCEDURAL_PREFIX):
        parts = spec[len(PROCEDURAL_PREFIX) :].split(":")
        seed = 0
        if len(parts) > 2 or not parts[0]:
            raise CommandError(f"bad procedural motion {spec!r}; use procedural:walking[:SEED]")
        if len(parts) == 2:
            try:
                seed = int(parts[1])
            except ValueError:
                raise CommandError(f"bad seed in {spec!r}") from None
        try:
            return mocap.procedural.generate(
                parts[0], n_frames=DEFAULT_PROCEDURAL_FRAMES, seed=seed
            )
        except ValueError as exc:
            raise CommandError(str(exc)) from None
    if spec.lower().endswith(".npz"):
        return mocap.load_npz(spec)
    return mocap.load(spec, skeleton=asf, drop_reference_frame=drop)


def _same_file(a: str | os.PathLike[str], b: str | os.PathLike[str]) -> bool:
    pa, pb = Path(a), Path(b)
    try:
        if pa.exists() and pb.exists():
            return os.path.samefile(pa, pb)
    except OSError:
        pass
    return pa.resolve() == pb.resolve()


def _check_output(output: str, inputs: Sequence[str | None]) -> Path:
    out = Path(output)
    # an AMC reads the ASF found beside it (read_amc's candidates): an input too
    inputs = list(inputs)
    for src in list(inputs):
        if src and src.lower().endswith(".amc"):
            p = Path(src)
            inputs += [str(p.with_name(p.stem.split("_")[0] + ".asf")), str(p.with_suffix(".asf"))]
    for src in inputs:
        if src and not src.startswith(PROCEDURAL_PREFIX) and _same_file(out, src):
            raise CommandError(f"refusing to overwrite the input file {src}")
    if out.exists() and out.is_dir():
        raise CommandError(f"output {output} is a directory")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise CommandError(f"output directory {parent} does not exist")
    return out


def _drop_option(value: str) -> Any:
    return {"auto": "auto", "yes": True, "no": False}[value]


def _make_estimator(
    method: str,
    n_components: int | None,
    sigma: float | None,
    fraction: float,
    window: int = 1,
    preimage: str | None = None,
    preimage_lambda: float | None = None,
) -> Any:
    gk = _estimators()
    win = {} if window == 1 else {"window": window}
    if method == "pca":
        if preimage is not None or preimage_lambda is not None:
            raise CommandError(
                "--preimage and --preimage-lambda apply to --method kpca and gkpca, not pca"
            )
        return gk.PCADenoiser(n_components=n_components, **win)
    pre: dict[str, Any] = {}
    if preimage is not None:
        pre["preimage"] = preimage
    if preimage_lambda is not None:
        if preimage not in (None, "fixed-point"):
            raise CommandError(
                f"--preimage-lambda applies to --preimage fixed-point, not {preimage}"
            )
        pre["preimage_lambda"] = preimage_lambda
    if method == "kpca":
        return gk.KernelPCADenoiser(n_components=n_components, sigma=sigma, **win, **pre)
    cls = getattr(gk, "GreedyKernelPCADenoiser", None)
    if cls is None:
        raise CommandError("GreedyKernelPCADenoiser is not available in this build of gkpca")
    return cls(n_components=n_components, sigma=sigma, fraction=fraction, **win, **pre)


def _denoise_chunked(
    est: Any, X: NDArray[np.float64], label: str, quiet: bool, chunk: int = 256
) -> NDArray[np.float64]:
    out = np.empty_like(X)
    starts = range(0, len(X), chunk)
    with Progress(len(starts), label, enabled=not quiet) as bar:
        for s in starts:
            out[s : s + chunk] = est.denoise(X[s : s + chunk])
            bar.advance()
    return out


def _mse(A: NDArray[np.float64], B: NDArray[np.float64]) -> float:
    """The seed's cost: mean over frames of the squared pose-vector error."""
    return float(np.mean(np.sum((A - B) ** 2, axis=1)))


#: Suffixes ``denoise`` and ``noise`` write: BVH (the motion), or the pose matrix.
MOTION_OUTPUTS = (".bvh", ".npy", ".csv", ".npz")


def _check_motion_output(out: Path) -> None:
    if out.suffix.lower() not in MOTION_OUTPUTS:
        raise CommandError(
            f"cannot write {out.name!r}: the output suffix must be .bvh (the motion), .npy or "
            ".csv (the pose matrix, frames x values), or .npz (a take with gaps and its mask)"
        )


def _save_motion(motion: Any, out: Path) -> None:
    """Write ``motion`` as its suffix says (:func:`gkpca.batch.save_motion`)."""
    from .batch import save_motion

    save_motion(motion, out)


def _tune(est: Any, X: NDArray[np.float64], noise: float | None, quiet: bool) -> Any:
    """``gkpca fit --tune``: pick the setting by held-out de-noising of the training motion."""
    gk = _estimators()
    if not isinstance(est, (gk.PCADenoiser, gk.KernelPCADenoiser)):
        raise CommandError(
            f"--tune applies to --method pca, kpca and gkpca, not {type(est).__name__}"
        )
    std = noise if noise is not None else 0.5 * float(np.mean(np.std(X, axis=0)))
    best = gk.tune(est, X, std, random_state=0)
    if not quiet:
        print(f"tuned (noise std {std:.4g}): {best.best_params_}", file=sys.stderr)
    return best


# --------------------------------------------------------------------------- commands
def cmd_fit(args: argparse.Namespace) -> int:
    out = _check_output(args.output, list(args.train) + [args.asf])
    motions = []
    with Progress(len(args.train), "loading", enabled=not args.quiet) as bar:
        for spec in args.train:
            motions.append(_load_motion(spec, args.asf, _drop_option(args.drop_reference_frame)))
            bar.advance()
    dims = {m.n_pose_features for m in motions}
    if len(dims) != 1:
        raise CommandError(
            f"training motions have different pose sizes {sorted(dims)}; use one skeleton"
        )
    columns = motions[0].pose_columns
    for spec, m in zip(args.train, motions, strict=True):
        if m.pose_columns != columns:
            raise CommandError(f"{spec}: skeleton differs from {args.train[0]} (joint names)")
    if len(motions) > 1 and args.window > 1:
        raise CommandError(
            f"--window {args.window} needs one training motion (windows would span the joins "
            f"of the {len(motions)} motions)"
        )
    X = np.concatenate([m.poses for m in motions])
    if args.window > len(X):
        raise CommandError(
            f"--window {args.window} is longer than the training motion ({len(X)} frames)"
        )
    if args.method == "auto":
        from ._motion_denoiser import cli_estimator

        est = cli_estimator(args, motions[0].fps, CommandError)
    else:
        est = _make_estimator(
            args.method,
            args.n_components,
            args.sigma,
            args.fraction,
            window=args.window,
            preimage=args.preimage,
            preimage_lambda=args.preimage_lambda,
        )
    if getattr(args, "tune", False):
        est = _tune(est, X, args.tune_noise, args.quiet)
    else:
        with Progress(
            1, f"fitting {args.method} on {len(X)} poses x {X.shape[1]}", enabled=not args.quiet
        ) as bar:
            est.fit(X)
            bar.advance()
    from ._skeleton_check import motion_info

    est.motion_info_ = motion_info(motions[0])
    est.save(str(out))
    if not args.quiet:
        print(f"wrote {out}", file=sys.stderr)
    return 0


def _is_batch(args: argparse.Namespace) -> bool:
    """Several inputs, a folder or a pattern, or an output folder: the batch form."""
    inputs = args.input
    one = inputs[0]
    return (
        len(inputs) > 1
        or Path(one).is_dir()
        or (not Path(one).exists() and any(c in one for c in "*?["))
        or Path(args.output).is_dir()
        or (not Path(args.output).exists() and not Path(args.output).suffix)
        or args.scheduler is not None
    )


def cmd_denoise(args: argparse.Namespace) -> int:
    if _is_batch(args):
        return _denoise_batch(args)
    if args.force or args.jobs is not None:
        raise CommandError("--force and --jobs apply to a batch (an output folder)")
    (args.input,) = args.input
    out = _check_output(args.output, [args.input, args.model, args.asf])
    _check_motion_output(out)
    from . import batch
    from ._skeleton_check import parse_joint_map

    est = _estimators().load(args.model)
    drop = _drop_option(args.drop_reference_frame)
    if args.input.startswith(PROCEDURAL_PREFIX):
        motion = _load_motion(args.input, args.asf, drop)
        if args.robust:  # the spike detector needs the whole take, in time order
            Z = est.denoise(motion.poses, robust=True, parents=motion.pose_parents)
        else:
            Z = _denoise_chunked(est, motion.poses, "de-noising", args.quiet)
        _save_motion(motion.with_poses(Z, twist=args.twist), out)
    else:
        lines: list[str] = []
        with Progress(1, "de-noising", enabled=not args.quiet) as bar:
            batch.denoise_file(
                est,
                args.input,
                out,
                asf=args.asf,
                drop_reference_frame=drop,
                twist=args.twist,
                model_name=f"model {args.model}",
                check_skeleton=not args.ignore_skeleton,
                joint_map=parse_joint_map(args.map_joints),
                report=lines.append,
                robust=args.robust,
            )
            bar.advance()
        for line in lines:  # what was done is said even with -q; only the frame note is not
            if not (args.quiet and line.startswith("reference frame")):
                print(f"gkpca: {line}", file=sys.stderr)
    if not args.quiet:
        print(f"wrote {out}", file=sys.stderr)
    return 0


def _denoise_batch(args: argparse.Namespace) -> int:
    from . import batch
    from ._skeleton_check import parse_joint_map

    client = batch.connect(args.scheduler) if args.scheduler is not None else None
    try:
        result = batch.denoise_files(
            args.input,
            args.model,
            args.output,
            jobs=args.jobs,
            force=args.force,
            client=client,
            asf=args.asf,
            drop_reference_frame=_drop_option(args.drop_reference_frame),
            twist=args.twist,
            check_skeleton=not args.ignore_skeleton,
            joint_map=parse_joint_map(args.map_joints),
            robust=args.robust,
            summary=args.summary,
            progress=not args.quiet,
        )
    finally:
        if client is not None:
            client.close()
    if not args.quiet or result.failed:
        batch.print_report(result)
    return 1 if result.failed else 0


def cmd_noise(args: argparse.Namespace) -> int:
    from . import _noise_cli

    out = _check_output(args.output, [args.input, args.asf])
    _check_motion_output(out)
    if args.model == "gaps" and out.suffix.lower() != ".npz":
        return _noise_cli.run(args, None, out)  # refused before the input is read
    motion = _load_motion(args.input, args.asf, _drop_option(args.drop_reference_frame))
    return _noise_cli.run(args, motion, out)


def cmd_view(args: argparse.Namespace) -> int:
    out = _check_output(args.output, list(args.inputs) + [args.asf])
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4", ".png", ".svg", ".pdf"):
        raise CommandError(f"output must be .gif, .mp4, .png, .svg or .pdf, got {out.name!r}")
    labels = args.labels.split(",") if args.labels else None
    if labels is not None and len(labels) != len(args.inputs):
        raise CommandError(f"--labels has {len(labels)} names for {len(args.inputs)} inputs")
    if args.errors and not args.reference:
        raise CommandError("--errors needs --reference CLEAN")
    motions = [
        _load_motion(s, args.asf, _drop_option(args.drop_reference_frame)) for s in args.inputs
    ]
    reference = None
    if args.reference:
        reference = _load_motion(args.reference, args.asf, _drop_option(args.drop_reference_frame))
    _render(
        motions,
        out,
        labels or [Path(s).stem if ":" not in s else s for s in args.inputs],
        args,
        reference=reference,
        first_frame=int(motions[0].reference_frame_dropped),  # frame numbers of the file
    )
    print(out)
    if args.errors:
        _plot_errors(args, motions, labels)
    return 0


def _plot_errors(args: argparse.Namespace, motions: list[Any], labels: list[str] | None) -> None:
    """``gkpca view --reference CLEAN --errors errors.png``: error per joint and over time."""
    from . import metrics, viz

    out = _check_output(args.errors, list(args.inputs) + [args.reference, args.asf, args.output])
    ref = _load_motion(args.reference, args.asf, _drop_option(args.drop_reference_frame))
    names = labels or [Path(s).stem if ":" not in s else s for s in args.inputs]
    viz.plot_errors(motions, ref, out, names)
    unit = "mm" if ref.unit_mm is not None else "file units"
    nan = float("nan")
    for name, m in zip(names, motions, strict=True):
        s = metrics.summary(m, ref)
        k = "_mm" if "mpjpe_mm" in s else ""
        print(
            f"{name} against {Path(args.reference).name}: mean joint error "
            f"{s['mpjpe' + k]:.4g} {unit}, acceleration error "
            f"{s.get('acceleration_error' + k, nan):.4g} {unit}/s^2 (reference's acceleration "
            f"{s.get('reference_acceleration', nan) * (ref.unit_mm or 1.0):.4g}), "
            f"bone-length error {s.get('bone_length_error' + k, nan):.3g} {unit}"
        )
    print(f"{out} (errors in {unit})")


def _render(
    motions: list[Any],
    out: Path,
    labels: list[str],
    args: argparse.Namespace,
    reference: Any = None,
    first_frame: int = 0,
) -> None:
    try:
        from . import viz
    except ImportError as exc:  # pragma: no cover
        raise CommandError(str(exc)) from None
    try:
        viz._pyplot()
    except ImportError as exc:
        raise CommandError(str(exc)) from None
    import warnings

    where = {"reference": reference, "first_frame": first_frame}
    with Progress(1, f"drawing {out.name}", enabled=not args.quiet) as bar:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", UserWarning)
            if out.suffix.lower() in (".gif", ".mp4"):
                viz.animate(
                    motions,
                    out,
                    labels,
                    fps=args.fps,
                    max_frames=args.max_frames,
                    azimuth=args.azimuth,
                    **where,
                )
            else:
                viz.plot_strip(
                    motions, out, labels, n_columns=args.columns, azimuth=args.azimuth, **where
                )
        bar.advance()
    for w in caught:  # e.g. an animation cut short by --max-frames
        print(f"gkpca: notice: {w.message}", file=sys.stderr)


def cmd_demo(args: argparse.Namespace) -> int:
    out = _check_output(args.output, [args.input, args.asf])
    mocap = _mocap()
    if args.input:
        motion = _load_motion(args.input, args.asf, _drop_option(args.drop_reference_frame))
        if args.frames:
            motion = motion[: args.frames]
        # A held-out protocol on one file: train on the first 60% of frames, test on the rest.
        cut = max(1, int(round(0.6 * motion.n_frames)))
        train, clean = motion[:cut], motion[cut:]
        if clean.n_frames == 0:
            raise CommandError(f"{args.input}: too few frames to hold out a test part")
    else:
        # Train on one procedural trial, de-noise another (a different seed).
        n = args.frames or 480
        train = mocap.procedural.generate(args.motion, n_frames=n, seed=args.seed)
        clean = mocap.procedural.generate(args.motion, n_frames=n, seed=args.seed + 1)
    X = clean.poses
    X_train = train.poses
    rng = np.random.default_rng(args.seed)
    noisy = X + rng.normal(0.0, args.std, X.shape)
    rows = [("noisy input", "-", "-", _mse(noisy, X), 0.0)]
    results: dict[str, NDArray[np.float64]] = {}
    methods = [("PCA", "pca"), ("KPCA", "kpca"), ("GKPCA", "gkpca")]
    with Progress(len(methods), "de-noising with PCA, KPCA, GKPCA", enabled=not args.quiet) as bar:
        for label, method in methods:
            k = args.n_components if method != "pca" else args.pca_components
            try:
                est = _make_estimator(method, k, args.sigma, args.fraction)
            except CommandError as exc:
                print(f"gkpca: warning: {exc}; skipping {label}", file=sys.stderr)
                bar.advance()
                continue
            t0 = time.perf_counter()
            est.fit(X_train)
            Z = est.denoise(noisy)
            dt = time.perf_counter() - t0
            results[label] = Z
            basis = getattr(est, "basis_indices_", None)
            n_train = len(X_train) if basis is None else len(basis)
            rows.append(
                (label, str(getattr(est, "n_components_", k)), str(n_train), _mse(Z, X), dt)
            )
            bar.advance()
    # The default, told nothing about the noise (the seed's methods above are given k, sigma).
    t0 = time.perf_counter()
    auto = _estimators().MotionDenoiser(fps=train.fps).fit(X_train)
    Z = auto.denoise(noisy)
    rows.append(("default", "auto", str(len(X_train)), _mse(Z, X), time.perf_counter() - t0))
    if args.input:
        source = f"{args.input}: trained on frames 1-{train.n_frames}, tested on the rest"
    else:
        source = (
            f"procedural {args.motion}: trained on seed {args.seed}, tested on seed {args.seed + 1}"
        )
    print(
        f"motion: {source}; {train.n_frames} training and {clean.n_frames} test frames, "
        f"{X.shape[1]} pose values; noise std {args.std:g}"
    )
    print(f"{'method':<12} {'components':>10} {'training':>9} {'mse':>10} {'seconds':>8}")
    for name, comp, ntrain, mse, dt in rows:
        print(f"{name:<12} {comp:>10} {ntrain:>9} {mse:>10.4f} {dt:>8.2f}")
    best = "GKPCA" if "GKPCA" in results else ("KPCA" if "KPCA" in results else "PCA")
    panels = [clean.with_poses(noisy)]
    labels = ["noisy"]
    for name in ("PCA", best) if best != "PCA" else ("PCA",):
        if name in results:
            panels.append(clean.with_poses(results[name]))
            labels.append(name)
    panels.append(clean)
    labels.append("clean")
    _render(
        panels,
        out,
        labels,
        args,
        reference=len(panels) - 1,
        # frame numbers of the file: the test part starts after the training part
        first_frame=(train.n_frames + int(motion.reference_frame_dropped)) if args.input else 0,
    )
    print(f"picture: {out}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from . import experiments

    if args.data is not None and not Path(args.data).is_dir():
        raise CommandError(f"--data {args.data} is not a folder")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {args.out} exists and is not a folder")
    base = experiments.QUICK if args.quick else experiments.Config()
    config = replace(base, seed=args.seed)
    report = experiments.run(out, args.data, config, progress=not args.quiet)
    print(report.files["md"])
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    if getattr(args, "section", "main") == "gaps":
        from .evaluation.gaps import cli_run as gaps_run

        return gaps_run(args)
    from .evaluation import cli_run

    return cli_run(args)


# --------------------------------------------------------------------------- parser
def _add_input_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--asf",
        metavar="ASF",
        help="ASF skeleton for AMC inputs (default: <subject>.asf beside the AMC)",
    )
    p.add_argument(
        "--drop-reference-frame",
        choices=("auto", "yes", "no"),
        default="auto",
        help="drop a leading reference pose (cgspeed BVH files have one); default: auto-detect",
    )


def _add_picture_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fps", type=float, default=30.0, help="animation frame rate (default 30)")
    p.add_argument(
        "--max-frames",
        type=int,
        default=240,
        help="cap on animation frames; a longer motion is cut with a notice (default 240)",
    )
    p.add_argument("--columns", type=int, default=6, help="frames in a PNG strip (default 6)")
    p.add_argument(
        "--azimuth", type=float, default=35.0, help="camera angle about the vertical, degrees"
    )


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1: {text!r}")
    return v


def _fraction(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0 < v <= 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1]: {text!r}")
    return v


def _nonnegative_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (np.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"must be >= 0: {text!r}")
    return v


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be positive: {text!r}")
    return v


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's default in ``--help``: ``(default: X)`` unless the help already says
    ``default``; flags say ``(default: off)``."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "default" in text or not action.option_strings or action.default is argparse.SUPPRESS:
            return text
        if isinstance(action, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
            return f"{text} (default: {'off' if action.default is False else 'on'})"
        if action.default is None:
            return text
        return f"{text} (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """An argument parser (and, through ``add_subparsers``, sub-parsers) showing defaults."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("gkpca")
    except Exception:  # not installed as a distribution (a source checkout)
        from . import __version__

        return str(__version__)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``gkpca`` command."""
    parser = _Parser(
        prog="gkpca",
        description="De-noise human motion capture with PCA, kernel PCA and greedy kernel PCA.",
        epilog="Inputs: .bvh or .amc files, or procedural:walking / procedural:boxing[:SEED].",
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    parser.add_argument("--version", action="version", version=f"gkpca {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser(
        "fit",
        help="train a de-noiser on motion files",
        description="Train a de-noiser on the pose vectors of one or more motions and save it.",
    )
    p.add_argument("train", nargs="+", metavar="TRAIN", help="training motion files")
    p.add_argument("-o", "--output", required=True, metavar="MODEL", help="model file to write")
    p.add_argument(
        "--method",
        choices=("auto", "pca", "kpca", "gkpca"),
        default="auto",
        help="de-noiser (default auto: MotionDenoiser, tuned over noise levels, no noise "
        "level needed)",
    )
    p.add_argument(
        "--n-components",
        type=_positive_int,
        default=None,
        metavar="K",
        help="principal components kept (default: min(32, training frames); with --tune: tuned)",
    )
    p.add_argument(
        "--sigma",
        type=_positive_float,
        default=None,
        metavar="S",
        help="Gaussian kernel width (default: from the data)",
    )
    p.add_argument(
        "--fraction",
        type=_fraction,
        default=0.3,
        metavar="F",
        help="GKPCA reduced-set fraction (default 0.3)",
    )
    p.add_argument(
        "--window",
        type=_positive_int,
        default=1,
        metavar="W",
        help="temporal window: de-noise W consecutive frames at once, overlaps averaged "
        "(default 1: frame by frame)",
    )
    p.add_argument(
        "--preimage",
        choices=("fixed-point", "learned", "kwok-tsang"),
        default=None,
        help="pre-image of kpca/gkpca (default fixed-point)",
    )
    p.add_argument(
        "--preimage-lambda",
        type=_nonnegative_float,
        default=None,
        metavar="L",
        help="regularised fixed point: penalty L |z - x|^2 keeping the pre-image near the "
        "noisy pose (default 0, the seed's iteration)",
    )
    p.add_argument(
        "--tune",
        action="store_true",
        help="choose n_components (and sigma, window) by gkpca.tune: held-out blocks of the "
        "training motion with synthetic noise, then refit the best setting",
    )
    p.add_argument(
        "--tune-noise",
        type=_positive_float,
        default=None,
        metavar="S",
        help="noise std for --tune (default: 0.5 x the mean per-value std of the training poses)",
    )
    _add_input_options(p)
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser(
        "denoise",
        help="de-noise a motion file with a model",
        description="De-noise a motion's poses with a saved model and write the result as BVH. "
        "With several inputs, a folder or a pattern, OUT is a folder: the files run in "
        "parallel, keep their folder structure, done files are skipped (unless --force), a "
        "summary CSV is written and failures are listed at the end (exit status 1).",
    )
    p.add_argument(
        "input",
        nargs="+",
        metavar="INPUT",
        help="motion files, folders (searched recursively) or quoted patterns ('takes/**/*.bvh')",
    )
    p.add_argument(
        "-m", "--model", required=True, metavar="MODEL", help="model written by 'gkpca fit'"
    )
    p.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUT",
        help="file to write: .bvh (the motion), .npy or .csv (the pose matrix); for several "
        "inputs a folder (the inputs' structure kept)",
    )
    p.add_argument(
        "--jobs",
        type=_positive_int,
        default=None,
        metavar="N",
        help="batch: worker processes (default: one per core)",
    )
    p.add_argument("--force", action="store_true", help="batch: also redo files already de-noised")
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="batch: run on this Dask scheduler (tcp://host:8786 or a scheduler .json file; "
        "needs gkpca[dask]; default: none, on this machine)",
    )
    p.add_argument(
        "--summary",
        default=None,
        metavar="CSV",
        help="batch: the summary table to write (default OUT/summary.csv)",
    )
    p.add_argument(
        "--map-joints",
        metavar="OLD=NEW,...",
        help="rename the input's joints to the model's before comparing skeletons (default: none)",
    )
    p.add_argument(
        "--ignore-skeleton",
        action="store_true",
        help="de-noise even if the input's joint names or units differ from the model's",
    )
    p.add_argument(
        "--robust",
        action="store_true",
        help="also find spikes (joints far from the motion around them, swapped markers), "
        "replace them from the learned motion and say how many (docs/gaps.md)",
    )
    p.add_argument(
        "--twist",
        choices=("original", "rest"),
        default="original",
        help="where bone twists come from (see Motion.with_poses)",
    )
    _add_input_options(p)
    p.set_defaults(func=cmd_denoise)

    p = sub.add_parser(
        "noise",
        help="add noise, gaps or spikes to a motion's poses",
        description="Add noise in pose space (Gaussian, AR(1) jitter, gaps, spikes; see "
        "gkpca.noise) and write the noisy motion as BVH (rebuilt on the skeleton, so bone "
        "lengths stay), as the pose matrix (.npy, .csv) or as an .npz take (the exact "
        "pose-space values and the mask; gaps: .npz only). Prints what was added and the seed.",
    )
    p.add_argument("input", metavar="INPUT")
    p.add_argument(
        "--std",
        type=float,
        default=None,
        metavar="S",
        help="gaussian, ar1: noise standard deviation, in the file's length units (no default: "
        "those models need it)",
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="random seed (default 0)")
    p.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUTPUT",
        help="file to write: .bvh (the motion), .npy or .csv (the pose matrix), .npz (the "
        "take with its mask)",
    )
    from ._noise_cli import add_options as _add_noise_options

    _add_noise_options(p)
    _add_input_options(p)
    p.set_defaults(func=cmd_noise)

    p = sub.add_parser(
        "view",
        help="draw motions side by side",
        description="Draw stick figures of motions side by side: an animation "
        "(.gif, .mp4 with ffmpeg) or a strip of frames (.png).",
    )
    p.add_argument("inputs", nargs="+", metavar="INPUT")
    p.add_argument(
        "-o", "--output", required=True, metavar="PICTURE", help="anim.gif, anim.mp4 or strip.png"
    )
    p.add_argument("--labels", help="comma-separated panel titles (default: the file names)")
    p.add_argument(
        "--reference",
        metavar="CLEAN",
        help="clean motion to measure the inputs' errors against: each panel shows its pose "
        "error (default: none)",
    )
    p.add_argument(
        "--errors",
        metavar="ERRORS.png",
        help="with --reference: plot each input's error per joint and over time (default: none)",
    )
    _add_input_options(p)
    _add_picture_options(p)
    p.set_defaults(func=cmd_view)

    p = sub.add_parser(
        "demo",
        help="noise, de-noise with PCA/KPCA/GKPCA, print errors, draw",
        description="Add noise to a motion (default: the procedural walk), de-noise it with "
        "PCA, KPCA and GKPCA trained on the clean motion, print the error table and write "
        "a picture.",
    )
    p.add_argument(
        "--input",
        metavar="FILE",
        help="motion file instead of the procedural motion (default: the procedural motion)",
    )
    p.add_argument(
        "--motion",
        choices=("walking", "boxing"),
        default="walking",
        help="procedural motion (default walking)",
    )
    p.add_argument(
        "--frames",
        type=_positive_int,
        default=None,
        help="number of frames (procedural default 480; files: all)",
    )
    p.add_argument(
        "--std", type=float, default=0.5, metavar="S", help="pose-space noise std (default 0.5)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed of the noise and motions")
    p.add_argument(
        "--n-components",
        type=_positive_int,
        default=32,
        metavar="K",
        help="KPCA/GKPCA components (default 32)",
    )
    p.add_argument(
        "--pca-components",
        type=_positive_int,
        default=8,
        metavar="K",
        help="PCA components (default 8)",
    )
    p.add_argument(
        "--sigma",
        type=_positive_float,
        default=None,
        metavar="S",
        help="KPCA/GKPCA Gaussian width (default: the median distance between training poses)",
    )
    p.add_argument(
        "--fraction", type=_fraction, default=0.3, metavar="F", help="GKPCA reduced-set fraction"
    )
    p.add_argument(
        "-o",
        "--output",
        default="gkpca-demo.gif",
        metavar="PICTURE",
        help="picture to write (default gkpca-demo.gif)",
    )
    _add_input_options(p)
    _add_picture_options(p)
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "reproduce",
        help="run the seed's experiments (Figure 2, Figure 3, fraction sweep)",
        description="Tune PCA, KPCA and GKPCA on training motion only, then write the seed's "
        "Figure 2 and 3, a fraction sweep, results.md and results.csv (see gkpca.experiments).",
    )
    p.add_argument(
        "--data",
        metavar="DIR",
        help="folder with the CMU files 35_01.bvh, 35_02.bvh, 13_17.amc, 13.asf "
        "(default: the procedural motions)",
    )
    p.add_argument(
        "--out", default="gkpca-reproduce", metavar="DIR", help="output folder (created)"
    )
    p.add_argument("--seed", type=int, default=0, help="base random seed (default 0)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="a small smoke run (seconds; coarse grids, few levels): not the seed's numbers",
    )
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser(
        "evaluate",
        help="compare the default de-noiser with filters and the seed's models (issue 17)",
        description="Train on some trials, de-noise another trial and another subject at six "
        "noise levels; write results.md, results.csv and results.png (see gkpca.evaluation).",
    )
    p.add_argument(
        "--data",
        metavar="DIR",
        help="folder with cmu/ and bandai/ clips, as ../shared/data (default: procedural motions)",
    )
    p.add_argument("--out", default="gkpca-evaluate", metavar="DIR", help="output folder (created)")
    p.add_argument("--seed", type=int, default=0, help="base random seed (default 0)")
    p.add_argument("--quick", action="store_true", help="a smoke run (seconds): two levels")
    p.add_argument(
        "--section",
        choices=("main", "gaps"),
        default="main",
        help="main: de-noising at six noise levels (results.md); gaps: gap filling and spike "
        "removal (gaps.md, gaps.csv; issue 14)",
    )
    p.set_defaults(func=cmd_evaluate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``gkpca`` command line; return the exit status.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        0 on success, 1 on a failure (one line on stderr), 2 on a usage error.

    Examples
    --------
    >>> main(["noise", "procedural:walking", "--std", "0.1", "-o", "/nonexistent/x.bvh"])
    1
    """
    parser = build_parser()
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except SystemExit as exc:  # --help (0) or a usage error (2)
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print("gkpca: interrupted", file=sys.stderr)
        return 130
    except (
        CommandError,
        ValueError,
        OSError,
        RuntimeError,
        ImportError,
        KeyError,
        TypeError,
    ) as exc:
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if isinstance(exc, OSError) and exc.filename and exc.filename not in message:
            message = f"{exc.filename}: {message}"
        print(f"gkpca: error: {message}", file=sys.stderr)
        return 1
    except Exception as exc:  # an internal bug: still one line, traceback on request
        if os.environ.get("GKPCA_DEBUG"):
            raise
        print(
            f"gkpca: error: internal error ({type(exc).__name__}: {exc}); "
            "set GKPCA_DEBUG=1 for a traceback",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
