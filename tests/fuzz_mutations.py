"""Mutation operators and reader checks shared by the fuzz replay (tests/test_fuzz_readers.py,
inside ``make test``) and the fuzz campaign (tests/fuzz_campaign.py, ``make fuzz``).

Each reader check takes bytes and returns ``"valid"`` (a result that passes its own sanity
check) or ``"clean"`` (the package's error for bad input: ``MocapFormatError`` from the motion
readers, ``InputError`` from ``gkpca._io.loads``); any other exception propagates.
"""

from __future__ import annotations

import random
import re
from collections.abc import Callable

import numpy as np

from gkpca import InputError
from gkpca.mocap import MocapFormatError
from gkpca.mocap.asf import parse_amc, parse_asf
from gkpca.mocap.bvh import parse_bvh
from mocap_helpers import TINY_ASF, tiny_amc_text, tiny_bvh_text

NUMBERS = ["nan", "inf", "-inf", "1e308", "-1e308", "1e-320", str(10**30), str(2**64 + 1), "-0"]
CONTROLS = ["\x0b", "\x0c", "\x1c", "\x1d", "\x85", "\u2028", "\u2029", "\r", "\x00", "\t"]
_NUMBER = re.compile(rb"-?\d+(\.\d+)?(e-?\d+)?")


def flip(data: bytes, rnd: random.Random) -> bytes:
    if not data:
        return data
    b = bytearray(data)
    i = rnd.randrange(len(b))
    b[i] ^= 1 << rnd.randrange(8)
    return bytes(b)


def truncate(data: bytes, rnd: random.Random) -> bytes:
    return data[: rnd.randrange(len(data) + 1)]


def _lines(data: bytes) -> list[bytes]:
    return data.split(b"\n")


def delete_line(data: bytes, rnd: random.Random) -> bytes:
    lines = _lines(data)
    del lines[rnd.randrange(len(lines))]
    return b"\n".join(lines)


def duplicate_line(data: bytes, rnd: random.Random) -> bytes:
    lines = _lines(data)
    i = rnd.randrange(len(lines))
    lines[i:i] = [lines[i]] * rnd.choice([1, 2, 50])
    return b"\n".join(lines)


def replace_number(data: bytes, rnd: random.Random) -> bytes:
    spans = [m.span() for m in _NUMBER.finditer(data)]
    if not spans:
        return data
    a, b = rnd.choice(spans)
    return data[:a] + rnd.choice(NUMBERS).encode() + data[b:]


def control_char(data: bytes, rnd: random.Random) -> bytes:
    i = rnd.randrange(len(data) + 1)
    return data[:i] + rnd.choice(CONTROLS).encode("utf-8") + data[i:]


def bom(data: bytes, rnd: random.Random) -> bytes:
    return b"\xef\xbb\xbf" + data


def deep_nesting(data: bytes, rnd: random.Random) -> bytes:
    lines = _lines(data)
    i = rnd.randrange(len(lines) + 1)
    depth = rnd.choice([10, 500, 3000])
    block = [b"JOINT n%d { OFFSET 0 0 0" % k for k in range(depth)] + [b"}"] * depth
    if rnd.random() < 0.5:
        block = [b"{"] * depth + [b"}"] * depth
    lines[i:i] = block
    return b"\n".join(lines)


OPERATORS: list[Callable[[bytes, random.Random], bytes]] = [
    flip,
    truncate,
    delete_line,
    duplicate_line,
    replace_number,
    control_char,
    bom,
    deep_nesting,
]


def mutate(data: bytes, ops: list[tuple[int, int]]) -> bytes:
    """Apply ``ops`` (operator index, seed) in turn."""
    for op, seed in ops:
        data = OPERATORS[op % len(OPERATORS)](data, random.Random(seed))
    return data


def _decode(data: bytes) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def _motion_ok(m: object) -> str:
    poses = m.poses  # type: ignore[attr-defined]
    assert np.isfinite(poses).all(), "a motion with non-finite positions"
    assert m.frame_time > 0 and np.isfinite(1.0 / m.frame_time)  # type: ignore[attr-defined]
    return "valid"


def check_bvh(data: bytes) -> str:
    try:
        return _motion_ok(parse_bvh(_decode(data), "fuzz.bvh"))
    except MocapFormatError:
        return "clean"


_ASF = parse_asf(TINY_ASF, "tiny.asf")


def check_asf(data: bytes) -> str:
    try:
        parse_asf(_decode(data), "fuzz.asf")
        return "valid"
    except MocapFormatError:
        return "clean"


def check_amc(data: bytes) -> str:
    try:
        return _motion_ok(parse_amc(_decode(data), _ASF, "fuzz.amc"))
    except MocapFormatError:
        return "clean"


def check_model(data: bytes) -> str:
    from gkpca._io import loads

    try:
        est = loads(data, "fuzz.gkpca")
    except InputError:
        return "clean"
    X = np.random.default_rng(0).normal(size=(est._fitted_window() + 2, est.n_features_in_))
    try:
        Z = est.denoise(X)
    except (InputError, RuntimeError):  # settings it refuses; a numerical failure
        return "valid"
    assert np.isfinite(Z).all()
    return "valid"


def check_model_header(data: bytes) -> str:
    """``data`` is a model file whose header was mutated after the split: re-sealed with a
    correct header length and checksum, so that the mutations reach the header's parser."""
    import struct
    import zlib

    cut = data.find(b"\0SPLIT\0")
    # a mutation across the marker: all of it is the header, with an empty data section
    header, rest = (data, b"") if cut < 0 else (data[:cut], data[cut + 7 :])
    blob = struct.pack("<8sIQI", b"GKPCAMDL", 2, len(header), zlib.crc32(header)) + header + rest
    return check_model(blob)


def seeds() -> dict[str, list[bytes]]:
    """Valid inputs per reader."""
    from gkpca import GreedyKernelPCADenoiser, KernelPCADenoiser, PCADenoiser
    from gkpca._io import dumps

    X = np.random.default_rng(1).normal(size=(40, 4))
    models = [
        PCADenoiser(n_components=2).fit(X),
        KernelPCADenoiser(n_components=3, sigma=2.0).fit(X),
        KernelPCADenoiser(n_components=3, sigma=2.0, preimage="learned", window=2).fit(X),
        GreedyKernelPCADenoiser(n_components=2, sigma=2.0, random_state=0).fit(X),
    ]
    blobs = [dumps(m) for m in models]
    split = []
    for b in blobs:
        hlen = int.from_bytes(b[12:20], "little")
        split.append(b[24 : 24 + hlen] + b"\0SPLIT\0" + b[24 + hlen :])
    return {
        "model-header": split,
        "bvh": [tiny_bvh_text(4, seed=s).encode() for s in range(2)],
        "asf": [TINY_ASF.encode()],
        "amc": [tiny_amc_text(3, seed=s).encode() for s in range(2)],
        "model": blobs,
    }


CHECKS: dict[str, Callable[[bytes], str]] = {
    "bvh": check_bvh,
    "asf": check_asf,
    "amc": check_amc,
    "model": check_model,
    "model-header": check_model_header,
}
