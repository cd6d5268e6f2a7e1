"""The gkpca model file: versioned, documented, non-executable.

Layout (all integers little-endian)::

    offset  size  content
    0       8     magic b"GKPCAMDL"
    8       4     u32 format version (FORMAT_VERSION)
    12      8     u64 length H of the JSON header
    20      H     JSON header, UTF-8
    20+H    ...   data section: the arrays' raw bytes, each at its "offset" (relative to the
                  start of the data section, 8-byte aligned), C order, little-endian

The header holds ``format`` (``"gkpca-model"``), ``gkpca_version`` (informative),
``estimator`` (a class name from a fixed registry, never imported dynamically), ``params``
(``get_params()`` as JSON values; a generator ``random_state`` is stored as the seed the fit
drew from it), ``scalars`` (JSON values), ``arrays`` (name ->
``{"dtype": "<f8" | "<i8", "shape": [...], "offset": int}``), ``data_nbytes`` and
``data_crc32`` (zlib CRC-32 of the data section). Loading checks the magic, the version (a
newer one is refused), every shape, dtype and bound, the checksum and the finiteness of float
arrays, and raises ``InputError`` naming the file and the problem. Readers ignore header keys
and arrays they do not know; a change to the meaning of a file bumps ``FORMAT_VERSION``.

The Rust crate reads and writes the same files (``gkpca::Model`` in
``rust/gkpca/src/model.rs``; its README documents the format with the arrays of each
estimator), so a model saved here de-noises identically in a native tool and back.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._fsutil import write_atomic
from .exceptions import InputError

MAGIC = b"GKPCAMDL"
FORMAT_VERSION = 1
_PREFIX = struct.Struct("<8sIQ")
_DTYPES = {"<f8": np.dtype("<f8"), "<i8": np.dtype("<i8")}
_MAX_HEADER = 64 << 20


def _registry() -> dict[str, type]:
    from . import _estimators

    reg: dict[str, type] = {
        "PCADenoiser": _estimators.PCADenoiser,
        "KernelPCADenoiser": _estimators.KernelPCADenoiser,
    }
    try:
        from ._greedy import GreedyKernelPCADenoiser

        reg["GreedyKernelPCADenoiser"] = GreedyKernelPCADenoiser
    except ImportError:  # pragma: no cover - during development only
        pass
    from ._motion_denoiser import MotionDenoiser

    reg["MotionDenoiser"] = MotionDenoiser
    return reg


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
    hb = json.dumps(header, sort_keys=True, allow_nan=False).encode()
    return _PREFIX.pack(MAGIC, FORMAT_VERSION, len(hb)) + hb + data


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
    if hlen > _MAX_HEADER or _PREFIX.size + hlen > len(blob):
        raise fail(f"truncated or corrupt header (length {hlen}, file {len(blob)} bytes)")
    try:
        header = json.loads(
            blob[_PREFIX.size : _PREFIX.size + hlen].decode(), parse_constant=_reject_constant
        )
    except (UnicodeDecodeError, ValueError) as e:
        raise fail(f"header is not valid JSON ({e})") from None
    if not isinstance(header, dict):
        raise fail("header is not a JSON object")
    if header.get("format") != "gkpca-model":
        raise fail(f"header field 'format' is {header.get('format')!r}, not 'gkpca-model'")
    data = blob[_PREFIX.size + hlen :]
    try:
        nbytes = int(header["data_nbytes"])
        crc = int(header["data_crc32"])
        name = str(header["estimator"])
        meta = dict(header["arrays"])
        params = dict(header["params"])
        scalars = dict(header["scalars"])
    except (KeyError, TypeError, ValueError) as e:
        raise fail(f"header misses or mangles a field ({e})") from None
    if len(data) != nbytes:
        raise fail(f"data section has {len(data)} bytes, header says {nbytes} (truncated?)")
    if zlib.crc32(data) != crc:
        raise fail("data checksum mismatch (file corrupted or tampered with)")
    cls = _registry().get(name)
    if cls is None:
        raise fail(f"unknown estimator {name!r}")
    arrays: dict[str, NDArray[Any]] = {}
    for key, m in meta.items():
        try:
            dt = _DTYPES[m["dtype"]]
            shape = tuple(int(s) for s in m["shape"])
            off = int(m["offset"])
        except (KeyError, TypeError, ValueError):
            raise fail(f"array {key!r} has a malformed description {m!r}") from None
        if any(s < 0 for s in shape) or off < 0 or off % 8:
            raise fail(f"array {key!r}: bad shape {shape} or offset {off}")
        size = int(np.prod(shape, dtype=np.int64)) * dt.itemsize
        if off + size > len(data):
            raise fail(f"array {key!r} runs past the end of the data section")
        a = np.frombuffer(data, dtype=dt, count=size // dt.itemsize, offset=off).reshape(shape)
        if dt.kind == "f" and not np.isfinite(a).all():
            raise fail(f"array {key!r} holds non-finite values")
        arrays[key] = a.astype(dt.newbyteorder("="), copy=True)
    try:
        est = cls(**params)
        est._restore(scalars, arrays)
    except InputError as e:
        raise fail(str(e)) from None
    except (KeyError, TypeError) as e:
        raise fail(f"inconsistent contents ({e!r})") from None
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
