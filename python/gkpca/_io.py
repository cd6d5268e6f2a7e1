"""The gkpca model file: versioned, documented, non-executable.

Layout of version 2 (all integers little-endian)::

    offset  size  content
    0       8     magic b"GKPCAMDL"
    8       4     u32 format version (FORMAT_VERSION)
    12      8     u64 length H of the JSON header
    20      4     u32 CRC-32 (zlib's) of the H header bytes
    24      H     JSON header, UTF-8
    24+H    ...   data section: the arrays' raw bytes, each at its "offset" (relative to the
                  start of the data section, 8-byte aligned), C order, little-endian

Version 1 files (the same without the header checksum: the header starts at 20) are still
read. The header holds ``format`` (``"gkpca-model"``), ``gkpca_version`` (informative),
``estimator`` (a class name from a fixed registry, never imported dynamically), ``params``
(``get_params()`` as JSON values; a generator ``random_state`` is stored as the seed the fit
drew from it), ``scalars`` (JSON values), ``arrays`` (name ->
``{"dtype": "<f8" | "<i8", "shape": [...], "offset": int}``), ``data_nbytes`` and
``data_crc32`` (zlib CRC-32 of the data section), and optionally ``motion``: the skeleton the
model was fitted on (``joint_names``, a list of strings; ``fps``; ``units``, e.g. ``"cm"``),
which ``gkpca denoise`` compares with its input. The arrays, taken in the order of their
offsets, tile the data section: each starts where the previous one ends (rounded up to 8
bytes), without gaps or overlaps. Loading checks the magic, the version (a newer one is
refused), both checksums, every shape, dtype and bound, the tiling, the finiteness of float
arrays and numbers, the parameters a model kind requires (``preimage="learned"`` with the
learned pre-image's arrays, and only then), and raises ``InputError`` naming the file and the
field. Readers ignore header keys and arrays they do not know; a change to the meaning of a
file bumps ``FORMAT_VERSION``.

The Rust crate reads and writes the same files (``gkpca::Model`` in
``rust/gkpca/src/model/``; its README documents the format with the arrays of each
estimator), so a model saved here de-noises identically in a native tool and back.
"""

from __future__ import annotations

import json
import math
import os
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._fsutil import write_atomic
from ._registry import estimator_classes
from .exceptions import InputError

MAGIC = b"GKPCAMDL"
FORMAT_VERSION = 2
_PREFIX = struct.Struct("<8sIQ")  # magic, version, header length (every version)
_PREFIX_V2 = struct.Struct("<8sIQI")  # ... and the header's CRC-32 (version 2)
_INT_MAX = 2**63 - 1
_DTYPES = {"<f8": np.dtype("<f8"), "<i8": np.dtype("<i8")}
_MAX_HEADER = 64 << 20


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


def _reject_constant(name: str) -> Any:
    raise ValueError(f"non-finite number {name} in the header")


def dumps(est: Any) -> bytes:
    """Serialise a fitted estimator to the bytes of a model file."""
    name = type(est).__name__
    if name not in _registry():
        raise InputError(f"cannot save a {name}: not a gkpca estimator")
    est._check_fitted()
    arrays: dict[str, NDArray[Any]] = est._state_arrays()
    meta: dict[str, Any] = {}
    chunks: list[bytes] = []
    offset = 0
    for key, arr in arrays.items():
        a = np.asarray(arr)
        dt = "<i8" if a.dtype.kind in "iub" else "<f8"
        raw = np.ascontiguousarray(a, dtype=_DTYPES[dt]).tobytes()
        meta[key] = {"dtype": dt, "shape": list(a.shape), "offset": offset}
        pad = (-len(raw)) % 8
        chunks.append(raw + b"\0" * pad)
        offset += len(raw) + pad
    data = b"".join(chunks)
    from . import __version__

    header = {
        "format": "gkpca-model",
        "gkpca_version": __version__,
        "estimator": name,
        "params": _json_params(est),
        "scalars": est._state_scalars(),
        "arrays": meta,
        "data_nbytes": len(data),
        "data_crc32": zlib.crc32(data),
    }
    motion = getattr(est, "motion_info_", None)
    if motion is not None:
        header["motion"] = _motion_json(motion)
    hb = json.dumps(header, sort_keys=True, allow_nan=False).encode()
    return _PREFIX_V2.pack(MAGIC, FORMAT_VERSION, len(hb), zlib.crc32(hb)) + hb + data


def save(est: Any, path: str | os.PathLike[str]) -> None:
    """Save a fitted estimator to ``path`` atomically (see the module doc for the format).

    Examples
    --------
    >>> import numpy as np, tempfile, os, gkpca
    >>> p = os.path.join(tempfile.mkdtemp(), "pca.gkpca")
    >>> gkpca.save(gkpca.PCADenoiser(n_components=1).fit(np.eye(3)), p)
    >>> type(gkpca.load(p)).__name__
    'PCADenoiser'
    """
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


def _check_motion(entry: Any, fail: Any) -> dict[str, Any]:
    if not isinstance(entry, dict):
        raise fail("header field 'motion' is not an object")
    names = entry.get("joint_names")
    if names is not None and not (
        isinstance(names, list) and all(isinstance(n, str) for n in names)
    ):
        raise fail("header field 'motion.joint_names' is not a list of strings")
    fps = entry.get("fps")
    if fps is not None and not (
        isinstance(fps, (int, float))
        and not isinstance(fps, bool)
        and math.isfinite(fps)
        and fps > 0
    ):
        raise fail(f"header field 'motion.fps' must be a finite number > 0, got {fps!r}")
    units = entry.get("units")
    if units is not None and not isinstance(units, str):
        raise fail(f"header field 'motion.units' is not a string: {units!r}")
    return {"joint_names": names, "fps": fps, "units": units}


def _check_numbers(value: Any, where: str, fail: Any) -> None:
    """Every number in a JSON value fits a 64-bit integer or is a finite float."""
    stack = [(value, where)]
    while stack:
        v, w = stack.pop()
        if isinstance(v, bool) or v is None or isinstance(v, str):
            continue
        if isinstance(v, int):
            if not -_INT_MAX - 1 <= v <= _INT_MAX:
                raise fail(f"header field {w!r} is an integer out of the 64-bit range")
        elif isinstance(v, float):
            if not math.isfinite(v):
                raise fail(f"header field {w!r} is not a finite number")
        elif isinstance(v, dict):
            stack.extend((x, f"{w}.{k}") for k, x in v.items())
        elif isinstance(v, list):
            stack.extend((x, f"{w}[{i}]") for i, x in enumerate(v))


def _check_kernel_scalars(scalars: dict[str, Any], fail: Any) -> None:
    window = scalars.get("window", 1)
    if isinstance(window, bool) or not isinstance(window, int) or window < 1:
        raise fail(f"header field 'scalars.window' must be an integer >= 1, got {window!r}")
    kp = scalars.get("kernel_params")
    if kp is None:
        return
    if not isinstance(kp, dict):
        raise fail("header field 'scalars.kernel_params' is not an object")
    if not isinstance(kp.get("kernel"), str):
        raise fail("header field 'scalars.kernel_params.kernel' is not a string")
    degree = kp.get("degree", 3)
    if isinstance(degree, bool) or not isinstance(degree, int) or not 1 <= degree < 2**31:
        raise fail(
            f"header field 'scalars.kernel_params.degree' must be an integer in [1, 2**31), "
            f"got {degree!r}"
        )
    for key in ("sigma", "gamma", "coef0"):
        v = kp.get(key, 1.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise fail(f"header field 'scalars.kernel_params.{key}' is not a number: {v!r}")
    for key in ("k_mean", "preimage_sigma", "preimage_alpha"):
        v = scalars.get(key, 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise fail(f"header field 'scalars.{key}' is not a number: {v!r}")


_LEARNED = ("preimage_beta", "preimage_coef", "preimage_mean")


def loads(blob: bytes, source: str = "<bytes>") -> Any:
    """Rebuild an estimator from the bytes of a model file; ``source`` names it in errors."""

    def fail(msg: str) -> InputError:
        return InputError(f"{source}: not a valid gkpca model file: {msg}")

    if len(blob) < _PREFIX.size:
        raise fail(f"truncated ({len(blob)} bytes, the fixed prefix alone is {_PREFIX.size})")
    magic, version, hlen = _PREFIX.unpack_from(blob)
    if magic != MAGIC:
        raise fail("wrong magic bytes")
    if version > FORMAT_VERSION:
        raise fail(
            f"format version {version} is newer than this gkpca supports ({FORMAT_VERSION}); "
            "upgrade gkpca"
        )
    if version < 1:
        raise fail(f"unknown format version {version}")
    start = _PREFIX.size if version == 1 else _PREFIX_V2.size
    if len(blob) < start:
        raise fail(f"truncated ({len(blob)} bytes, the fixed prefix alone is {start})")
    if hlen > _MAX_HEADER or start + hlen > len(blob):
        raise fail(f"truncated or corrupt header (length {hlen}, file {len(blob)} bytes)")
    raw_header = blob[start : start + hlen]
    if version >= 2 and zlib.crc32(raw_header) != _PREFIX_V2.unpack_from(blob)[3]:
        raise fail("header checksum mismatch (file corrupted or tampered with)")
    try:
        header = json.loads(raw_header.decode(), parse_constant=_reject_constant)
    except RecursionError:
        raise fail("header is not valid JSON (nested too deeply)") from None
    except (UnicodeDecodeError, ValueError) as e:
        raise fail(f"header is not valid JSON ({e})") from None
    if not isinstance(header, dict):
        raise fail("header is not a JSON object")
    if header.get("format") != "gkpca-model":
        raise fail(f"header field 'format' is {header.get('format')!r}, not 'gkpca-model'")
    data = blob[start + hlen :]
    for key, kind in (
        ("data_nbytes", int),
        ("data_crc32", int),
        ("estimator", str),
        ("arrays", dict),
        ("params", dict),
        ("scalars", dict),
    ):
        if key not in header:
            raise fail(f"header misses the field {key!r}")
        v = header[key]
        if not isinstance(v, kind) or isinstance(v, bool):
            raise fail(f"header field {key!r} is not a{'n' if kind is int else ''} {kind.__name__}")
    nbytes, crc, name = header["data_nbytes"], header["data_crc32"], header["estimator"]
    meta, params, scalars = header["arrays"], header["params"], header["scalars"]
    _check_numbers(params, "params", fail)
    _check_numbers(scalars, "scalars", fail)
    if len(data) != nbytes:
        raise fail(f"data section has {len(data)} bytes, header says {nbytes} (truncated?)")
    if zlib.crc32(data) != crc:
        raise fail("data checksum mismatch (file corrupted or tampered with)")
    cls = _registry().get(name)
    if cls is None:
        raise fail(f"unknown estimator {name!r}")
    motion = _check_motion(header["motion"], fail) if "motion" in header else None
    arrays: dict[str, NDArray[Any]] = {}
    sections: list[tuple[int, int, str]] = []
    for key, m in meta.items():
        if not isinstance(m, dict):
            raise fail(f"array {key!r} has a malformed description {m!r}")
        dt = _DTYPES.get(m.get("dtype"))  # type: ignore[arg-type]
        shape, off = m.get("shape"), m.get("offset")
        if (
            dt is None
            or not isinstance(shape, list)
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in shape)
            or not isinstance(off, int)
            or isinstance(off, bool)
        ):
            raise fail(f"array {key!r} has a malformed description {m!r}")
        if any(v < 0 for v in shape) or off < 0 or off % 8:
            raise fail(f"array {key!r}: bad shape {shape} or offset {off}")
        size = math.prod(shape) * dt.itemsize  # Python integers: no wrap-around
        if off + size > len(data):
            raise fail(
                f"array {key!r} (shape {shape}, offset {off}) runs past the end of the data "
                f"section ({len(data)} bytes)"
            )
        sections.append((off, size, key))
        a = np.frombuffer(data, dtype=dt, count=size // dt.itemsize, offset=off).reshape(shape)
        if dt.kind == "f" and not np.isfinite(a).all():
            raise fail(f"array {key!r} holds non-finite values")
        arrays[key] = a.astype(dt.newbyteorder("="), copy=True)
    valid = set(cls._param_names())
    unknown = sorted(set(params) - valid)
    if unknown:
        raise fail(f"header field 'params.{unknown[0]}' is not a parameter of {name}")
    if "n_components" in valid and "n_components" not in params:
        raise fail("header field 'params.n_components' is missing")
    has_learned = [k for k in _LEARNED if k in arrays]
    if "preimage" in valid:
        want = params.get("preimage", "fixed-point")
        if has_learned and want != "learned":
            raise fail(
                "header field 'params.preimage' is missing or not 'learned', but the file "
                "holds a learned pre-image"
            )
        if want == "learned" and len(has_learned) != len(_LEARNED):
            raise fail(
                "params.preimage is 'learned' but the learned pre-image's arrays are missing"
            )
    elif has_learned:
        raise fail(f"a {name} has no pre-image, but the file holds one")
    _check_kernel_scalars(scalars, fail)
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
    end = 0
    for off, size, key in sorted(sections):
        if off != end:
            what = "overlaps the previous array" if off < end else "leaves a gap before it"
            raise fail(f"array {key!r} at offset {off} {what} (expected offset {end})")
        end = off + size + (-size) % 8
    if end != len(data):
        raise fail(f"the arrays end at byte {end} of the {len(data)}-byte data section")
    if motion is not None:
        est.motion_info_ = motion
    return est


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
        blob = p.read_bytes()
    except OSError as e:
        raise InputError(f"{p}: cannot read model file ({e.strerror})") from None
    return loads(blob, str(p))
