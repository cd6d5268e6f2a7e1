"""Saving and loading estimators: the mapping of a fitted estimator to the engine's model file
and back.

The engine owns the file format (``gkpca::model::format`` in ``rust/gkpca/src/model/``,
documented with the arrays of each estimator in ``rust/gkpca/README.md``): the magic
``GKPCAMDL``, the version (2; version 1 files, without the header checksum, are still read),
the JSON header and its CRC-32, the 8-byte aligned data section and its CRC-32, the atomic
write, and every load-time check (magic, version, both checksums, header size, every shape,
dtype and bound, the tiling of the data section, the finiteness of float arrays, the ``motion``
entry, the scalars the format names, and that a learned pre-image's arrays come with
``preimage="learned"``). ``_core.read_model_file`` / ``decode_model_file`` return the checked
header (JSON text) and arrays; ``_core.encode_model_file`` takes them, and ``save`` writes its
bytes with the package's atomic writer (``_fsutil.save_atomic``: a signal during the write
leaves neither a partial file nor a temporary one; ``_core.write_model_file``, the engine's
own atomic write for native tools, cannot clean up after SIGTERM). Errors name the file and
the field and are raised as ``InputError``.

This module only maps: an estimator to ``estimator`` (a class name from a fixed registry,
never imported dynamically), ``params`` (``get_params()`` as JSON values; a generator
``random_state`` is stored as the seed the fit drew from it), ``scalars``, the arrays and the
optional ``motion`` (``joint_names``, ``fps``, ``units``: the skeleton the model was fitted on,
which ``gkpca denoise`` compares with its input), and back, with the checks that are about
the estimator: a known class, parameters it has, ``n_components`` where it has one, and what
its ``_restore`` and ``_check_saved_params`` refuse. A model saved here de-noises identically
in a native tool (``gkpca::Model``) and back.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._fsutil import write_atomic
from ._registry import estimator_classes
from .exceptions import InputError


def _registry() -> dict[str, type]:
    """The estimator classes a file may name: ``gkpca._registry``, which the estimator modules
    fill when they are imported (this module never imports them)."""
    return estimator_classes()


def _json_params(est: Any) -> dict[str, Any]:
    """``get_params()`` as JSON values: NumPy scalars become Python numbers, and a
    ``random_state`` that is a generator is replaced by the seed the fit drew from it
    (``seed_``), which reproduces the fit."""
    out: dict[str, Any] = {}
    for key, value in est.get_params().items():
        if isinstance(value, np.generic):
            value = value.item()
        if key == "random_state" and not (value is None or isinstance(value, int)):
            value = int(est.seed_)
        if not (value is None or isinstance(value, (bool, int, float, str))):
            raise InputError(
                f"cannot save {type(est).__name__}: parameter {key}={value!r} is not a number, "
                "string or None"
            )
        out[key] = value
    return out


def _file_parts(est: Any) -> tuple[str, dict[str, NDArray[Any]]]:
    """The header (JSON text) and arrays of a fitted estimator's model file."""
    name = type(est).__name__
    if name not in _registry():
        raise InputError(f"cannot save a {name}: not a gkpca estimator")
    est._check_fitted()
    arrays: dict[str, NDArray[Any]] = {}
    for key, arr in est._state_arrays().items():
        a = np.asarray(arr)
        arrays[key] = np.ascontiguousarray(
            a, dtype=np.int64 if a.dtype.kind in "iub" else np.float64
        )
    from . import __version__

    header: dict[str, Any] = {
        "gkpca_version": __version__,
        "estimator": name,
        "params": _json_params(est),
        "scalars": est._state_scalars(),
    }
    motion = getattr(est, "motion_info_", None)
    if motion is not None:
        header["motion"] = _motion_json(motion)
    try:
        text = json.dumps(header, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise InputError(f"cannot save {name}: {e}") from None
    return text, arrays


def dumps(est: Any) -> bytes:
    """Serialise a fitted estimator to the bytes of a model file."""
    return bytes(_core.encode_model_file(*_file_parts(est)))


def save(est: Any, path: str | os.PathLike[str]) -> None:
    """Save a fitted estimator to ``path`` atomically (the engine writes the file; see the
    module doc).

    Examples
    --------
    >>> import numpy as np, tempfile, os, gkpca
    >>> p = os.path.join(tempfile.mkdtemp(), "pca.gkpca")
    >>> gkpca.save(gkpca.PCADenoiser(n_components=1).fit(np.eye(3)), p)
    >>> type(gkpca.load(p)).__name__
    'PCADenoiser'
    """
    # the engine encodes; the package's one atomic writer writes, so that SIGTERM or SIGHUP
    # during the write leaves neither a partial target nor a temporary file
    write_atomic(path, dumps(est))


def _motion_json(motion: Any) -> dict[str, Any]:
    """The ``motion`` header entry from an estimator's ``motion_info_``."""
    out: dict[str, Any] = {}
    names = motion.get("joint_names")
    if names is not None:
        out["joint_names"] = [str(n) for n in names]
    fps = motion.get("fps")
    if fps is not None:
        out["fps"] = float(fps)
    units = motion.get("units")
    if units is not None:
        out["units"] = str(units)
    return out


def _estimator(header_json: str, arrays: dict[str, NDArray[Any]], source: str) -> Any:
    """The estimator of a checked header and its arrays; ``source`` names the file in errors."""

    def fail(msg: str) -> InputError:
        return InputError(f"{source}: not a valid gkpca model file: {msg}")

    header = json.loads(header_json)
    name, params, scalars = header["estimator"], header["params"], header["scalars"]
    cls = _registry().get(name)
    if cls is None:
        raise fail(f"unknown estimator {name!r}")
    valid = set(cls._param_names())
    unknown = sorted(set(params) - valid)
    if unknown:
        raise fail(f"header field 'params.{unknown[0]}' is not a parameter of {name}")
    if "n_components" in valid and "n_components" not in params:
        raise fail("header field 'params.n_components' is missing")
    try:
        est = cls(**params)
        est._restore(scalars, arrays)
        check = getattr(est, "_check_saved_params", None)
        if check is not None:
            check()
    except InputError as e:
        raise fail(str(e)) from None
    except (KeyError, TypeError, ValueError, OverflowError, IndexError, AttributeError) as e:
        raise fail(f"inconsistent contents ({e!r})") from None
    motion = header.get("motion")
    if motion is not None:
        est.motion_info_ = {k: motion.get(k) for k in ("joint_names", "fps", "units")}
    return est


def loads(blob: bytes, source: str = "<bytes>") -> Any:
    """Rebuild an estimator from the bytes of a model file; ``source`` names it in errors."""
    return _estimator(*_core.decode_model_file(bytes(blob), source), source)


def load(path: str | os.PathLike[str]) -> Any:
    """Load an estimator saved with ``save`` (or ``est.save``).

    Raises ``InputError`` naming the file when it is truncated, tampered with, of a future
    format version, or otherwise invalid.

    Examples
    --------
    >>> import gkpca, tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "bad.gkpca")
    >>> _ = open(p, "wb").write(b"nonsense")
    >>> try:
    ...     gkpca.load(p)
    ... except gkpca.InputError as e:
    ...     print("not a valid gkpca model file" in str(e))
    True
    """
    p = Path(path)
    try:
        header, arrays = _core.read_model_file(str(p))
    except OSError as e:
        raise InputError(f"{p}: cannot read model file ({e})") from None
    return _estimator(header, arrays, str(p))
