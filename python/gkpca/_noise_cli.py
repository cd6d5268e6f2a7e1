"""``gkpca noise``: its options beyond ``--std``/``--seed`` and what it does with them
(:mod:`gkpca.noise`; :mod:`gkpca.cli` builds the parser and calls :func:`run`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from . import noise

__all__ = ["add_options", "run"]


def _length(text: str) -> tuple[int, int]:
    parts = text.replace(":", ",").split(",")
    try:
        vals = [int(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N or MIN,MAX frames, got {text!r}") from None
    if len(vals) == 1:
        vals = vals * 2
    if len(vals) != 2 or vals[0] < 1 or vals[1] < vals[0]:
        raise argparse.ArgumentTypeError(f"expected 1 <= MIN <= MAX, got {text!r}")
    return vals[0], vals[1]


def add_options(p: argparse.ArgumentParser) -> None:
    """The noise-model options of ``gkpca noise`` (``--std`` and ``--seed`` are cli's)."""
    p.add_argument(
        "--model",
        choices=noise.MODELS,
        default="gaussian",
        help="noise model (default gaussian): gaussian (--std), ar1 (--std, --rho: temporally "
        "correlated jitter), gaps (--gaps, --gap-length, --joints, --whole-frames: missing "
        "data, written as NaN: .npz output only), spikes (--rate, --magnitude, --swaps)",
    )
    p.add_argument(
        "--rho",
        type=float,
        default=None,
        help="ar1: lag-1 autocorrelation in (-1, 1) (default 0.9)",
    )
    p.add_argument("--gaps", type=int, default=None, metavar="N", help="gaps: how many (default 5)")
    p.add_argument(
        "--gap-length",
        type=_length,
        default=None,
        metavar="MIN,MAX",
        help="gaps: length range in frames (default 5,120), or one length",
    )
    p.add_argument(
        "--joints",
        default=None,
        metavar="J1,J2",
        help="gaps, spikes: joints that may be hit, by name or pose 3-block index (default: all)",
    )
    p.add_argument(
        "--whole-frames",
        type=float,
        default=None,
        metavar="P",
        help="gaps: probability that a gap removes every joint (default 0)",
    )
    p.add_argument(
        "--rate",
        type=float,
        default=None,
        metavar="F",
        help="spikes: fraction of frames spiked (default 0.02)",
    )
    p.add_argument(
        "--magnitude",
        type=float,
        default=None,
        metavar="M",
        help="spikes: size per coordinate, in units of --spike-unit (default 10)",
    )
    p.add_argument(
        "--spike-unit",
        default=None,
        metavar="U",
        help="spikes: the unit of --magnitude: a length in the file's units, or 'sd' (the "
        "mean per-coordinate std of the poses); default 1 (absolute)",
    )
    p.add_argument(
        "--swaps",
        type=float,
        default=None,
        metavar="F",
        help="spikes: fraction of spikes where a joint takes another joint's place (default 0)",
    )


def _joint_list(text: str | None, names: list[str]) -> list[int] | None:
    if text is None:
        return None
    out = []
    for tok in (t.strip() for t in text.split(",") if t.strip()):
        if tok in names:
            out.append(names.index(tok))
        elif tok.isdigit():
            out.append(int(tok))
        else:
            raise ValueError(
                f"--joints: {tok!r} is neither a joint of the input nor an index (joints: "
                f"{', '.join(names)})"
            )
    if not out:
        raise ValueError("--joints is empty")
    return out


def _joint_names(motion: Any) -> list[str]:
    if hasattr(motion, "joint_names"):
        return list(motion.joint_names)
    names = motion.skeleton.names
    return [names[i] for i in motion.pose_nodes]


def _not_for(args: argparse.Namespace, model: str) -> None:
    per_model = {
        "std": ("gaussian", "ar1"),
        "rho": ("ar1",),
        "gaps": ("gaps",),
        "gap_length": ("gaps",),
        "whole_frames": ("gaps",),
        "joints": ("gaps", "spikes"),
        "rate": ("spikes",),
        "magnitude": ("spikes",),
        "spike_unit": ("spikes",),
        "swaps": ("spikes",),
    }
    for opt, models in per_model.items():
        if getattr(args, opt, None) is not None and model not in models:
            flag = "--" + opt.replace("_", "-")
            raise ValueError(f"{flag} applies to --model {' or '.join(models)}, not {model}")


def params(args: argparse.Namespace, motion: Any) -> dict[str, Any]:
    """The :func:`gkpca.noise.apply` parameters of the parsed options."""
    m = args.model
    _not_for(args, m)
    if m in ("gaussian", "ar1"):
        if args.std is None:
            raise ValueError(f"--model {m} needs --std S (the noise std, in the file's units)")
        if not (np.isfinite(args.std) and args.std >= 0):
            raise ValueError(f"--std must be a non-negative number, got {args.std}")
        if m == "gaussian":
            return {"std": args.std}
        return {"std": args.std, "rho": 0.9 if args.rho is None else args.rho}
    joints = _joint_list(args.joints, _joint_names(motion))
    if m == "gaps":
        out: dict[str, Any] = {
            "n_gaps": 5 if args.gaps is None else args.gaps,
            "length": (5, 120) if args.gap_length is None else args.gap_length,
            "joints": joints,
        }
        if args.whole_frames is not None:
            out["whole_frames"] = args.whole_frames
        return out
    unit: Any = 1.0
    if args.spike_unit is not None:
        try:
            unit = args.spike_unit if args.spike_unit == "sd" else float(args.spike_unit)
        except ValueError:
            raise ValueError(
                f"--spike-unit must be a number or 'sd', got {args.spike_unit!r}"
            ) from None
    return {
        "rate": 0.02 if args.rate is None else args.rate,
        "magnitude": 10.0 if args.magnitude is None else args.magnitude,
        "swaps": 0.0 if args.swaps is None else args.swaps,
        "scale": unit,
        "joints": joints,
    }


def run(args: argparse.Namespace, motion: Any, out: Path) -> int:
    """Add the noise ``args`` ask for to ``motion``'s poses and write ``out``; say what was
    added on stderr (unless ``-q``)."""
    from . import mocap
    from .batch import save_motion

    suffix = out.suffix.lower()
    if args.model == "gaps" and suffix != ".npz":
        what = "BVH cannot hold a gap (missing joints)" if suffix == ".bvh" else "gaps need a mask"
        raise ValueError(
            f"cannot write {out.name!r}: {what}; write the take as .npz (poses with NaN, the "
            "mask, frame time, joint names)"
        )
    p = params(args, motion)
    rec = noise.apply(args.model, np.asarray(motion.poses, dtype=float), seed=args.seed, **p)
    meta = {
        "noise": {
            "model": rec.model,
            "params": rec.params,
            "seed": rec.seed,
            "events": rec.events,
        },
        "source": getattr(motion, "name", ""),
    }
    if suffix == ".npz":
        prior = getattr(motion, "mask", None)
        mask = np.isnan(rec.poses)  # the new gaps and any the input had
        if prior is not None:
            mask = mask | prior
        mocap.save_npz(
            out,
            rec.poses,
            mask=mask,
            frame_time=float(motion.frame_time),
            joint_names=_joint_names(motion),
            columns=list(motion.pose_columns),
            meta=meta,
            outliers=rec.mask if args.model == "spikes" else None,
        )
    else:
        save_motion(motion.with_poses(rec.poses), out)
    if not args.quiet:
        print(f"gkpca: {rec.summary()}", file=sys.stderr)
        if args.model == "gaps":
            for e in rec.events:
                who = (
                    "every joint" if len(e["joints"]) > 1 else _joint_names(motion)[e["joints"][0]]
                )
                end = e["start"] + e["length"] - 1
                print(
                    f"gkpca: gap: {who}, frames {e['start']}-{end} ({e['length']} frames)",
                    file=sys.stderr,
                )
        if suffix != ".npz" and hasattr(motion, "skeleton"):
            print(
                "gkpca: note: the motion is rebuilt on its skeleton (bone lengths kept), so the "
                "noise is projected onto it; .npz keeps the exact pose-space noise",
                file=sys.stderr,
            )
        print(f"reference frame: {motion.reference_frame_summary()}", file=sys.stderr)
        print(f"wrote {out}", file=sys.stderr)
    return 0
