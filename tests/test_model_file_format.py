"""The model-file container, owned by the engine (``gkpca::model::format``) and reached through
``gkpca._core``: any set of float64 / int64 arrays round-trips bit for bit, the bytes follow
the documented layout (checked here with an independent reader written with ``struct`` and
``zlib``), and every kind of damage fails with ``InputError`` naming the file and the field."""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import gkpca
from gkpca import InputError, KernelPCADenoiser, _core

PREFIX = struct.Struct("<8sIQI")


def read_independently(blob: bytes) -> tuple[dict, dict[str, np.ndarray]]:
    """The documented layout, read without the engine: prefix, header CRC, data CRC,
    8-byte aligned arrays that tile the data section."""
    magic, version, hlen, hcrc = PREFIX.unpack_from(blob)
    assert (magic, version) == (b"GKPCAMDL", 2)
    hb = blob[PREFIX.size : PREFIX.size + hlen]
    assert zlib.crc32(hb) == hcrc
    header = json.loads(hb)
    data = blob[PREFIX.size + hlen :]
    assert header["data_nbytes"] == len(data) and header["data_crc32"] == zlib.crc32(data)
    arrays, end = {}, 0
    size = {k: 8 * int(np.prod(m["shape"], dtype=np.int64)) for k, m in header["arrays"].items()}
    for name, m in sorted(header["arrays"].items(), key=lambda kv: (kv[1]["offset"], size[kv[0]])):
        assert m["offset"] == end and m["offset"] % 8 == 0
        dt = np.dtype(m["dtype"])
        n = int(np.prod(m["shape"], dtype=np.int64))
        arrays[name] = np.frombuffer(data, dt, n, m["offset"]).reshape(m["shape"])
        end += n * 8
    assert end == len(data)
    return header, arrays


def write_independently(header: dict, arrays: dict[str, np.ndarray], version: int = 2) -> bytes:
    """A file assembled without the engine (version 1: no header checksum)."""
    meta, chunks, off = {}, [], 0
    for name, a in arrays.items():
        raw = np.ascontiguousarray(a, a.dtype.newbyteorder("<")).tobytes()
        meta[name] = {"dtype": a.dtype.newbyteorder("<").str, "shape": list(a.shape), "offset": off}
        chunks.append(raw)
        off += len(raw)
    data = b"".join(chunks)
    h = dict(header, format="gkpca-model", arrays=meta, data_nbytes=len(data))
    h["data_crc32"] = zlib.crc32(data)
    hb = json.dumps(h).encode()
    if version == 1:
        return struct.pack("<8sIQ", b"GKPCAMDL", 1, len(hb)) + hb + data
    return PREFIX.pack(b"GKPCAMDL", version, len(hb), zlib.crc32(hb)) + hb + data


names = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12)
shapes = hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4)
floats = hnp.arrays(np.float64, shapes, elements=st.floats(allow_nan=False, allow_infinity=False))
ints = hnp.arrays(np.int64, shapes)
array_sets = st.dictionaries(names, st.one_of(floats, ints), max_size=6)
json_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**63), 2**63 - 1),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=8),
)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


@settings(derandomize=True, max_examples=80, deadline=None)
@given(arrays=array_sets, params=st.dictionaries(st.text(max_size=6), json_scalars, max_size=4))
def test_any_array_set_round_trips_bit_for_bit(arrays, params):
    header = {"estimator": "Anything", "params": params, "scalars": {"note": "x"}}
    blob = bytes(_core.encode_model_file(json.dumps(header), arrays))
    h, back = _core.decode_model_file(blob, "mem")
    h = json.loads(h)
    assert back.keys() == arrays.keys()
    assert all(_same(back[k], arrays[k]) for k in arrays)
    assert h["params"] == params and h["estimator"] == "Anything"
    assert h["format"] == "gkpca-model" and h["scalars"] == {"note": "x"}
    # the bytes follow the documented layout, read without the engine
    h2, raw = read_independently(blob)
    assert h2["params"] == params
    assert all(_same(raw[k].astype(raw[k].dtype.newbyteorder("=")), arrays[k]) for k in arrays)
    # and a file assembled without the engine (versions 1 and 2) reads back the same
    for version in (1, 2):
        _, again = _core.decode_model_file(write_independently(header, arrays, version))
        assert all(_same(again[k], arrays[k]) for k in arrays)


def test_write_and_read_a_file_through_the_engine(tmp_path):
    arrays = {"b": np.arange(6.0).reshape(2, 3), "a": np.array([-1, 2**62], dtype=np.int64)}
    p = tmp_path / "m.gkpca"
    _core.write_model_file(
        str(p), json.dumps({"estimator": "X", "params": {}, "scalars": {}}), arrays
    )
    assert sorted(x.name for x in tmp_path.iterdir()) == ["m.gkpca"]  # no temporary file left
    h, back = _core.read_model_file(str(p))
    assert list(back) == ["b", "a"] and all(_same(back[k], arrays[k]) for k in arrays)
    assert json.loads(h)["arrays"]["a"] == {"dtype": "<i8", "shape": [2], "offset": 48}


@pytest.fixture(scope="module")
def blob() -> bytes:
    x = np.random.default_rng(0).normal(size=(40, 3))
    return gkpca._io.dumps(KernelPCADenoiser(n_components=3).fit(x))


def _edit(blob: bytes, change) -> bytes:
    header, arrays = read_independently(blob)
    data = bytearray(blob[PREFIX.size + PREFIX.unpack_from(blob)[2] :])
    change(header, data)
    hb = json.dumps(
        dict(header, data_nbytes=len(data), data_crc32=zlib.crc32(bytes(data)))
    ).encode()
    return PREFIX.pack(b"GKPCAMDL", 2, len(hb), zlib.crc32(hb)) + hb + bytes(data)


def _nan_in_alpha(h, d):
    off = h["arrays"]["alpha"]["offset"]
    d[off + 8 : off + 16] = struct.pack("<d", float("nan"))


def _overlap(h, d):
    h["arrays"]["eigenvalues"]["offset"] = h["arrays"]["alpha"]["offset"]


def _gap(h, d):
    del h["arrays"]["alpha"]


def _misaligned(h, d):
    h["arrays"]["alpha"]["offset"] += 4


def _dtype(h, d):
    h["arrays"]["alpha"]["dtype"] = "<f4"


def _window(h, d):
    h["scalars"]["window"] = 0


def _motion(h, d):
    h["motion"] = {"fps": -3}


def _header_crc(blob: bytes) -> bytes:
    b = bytearray(blob)
    b[PREFIX.size + 5] ^= 0x01  # a header byte: the data checksum cannot see it
    return bytes(b)


def _data_crc(blob: bytes) -> bytes:
    b = bytearray(blob)
    b[-3] ^= 0x10
    return bytes(b)


DAMAGE = {
    "magic": (lambda b: b"GKPCAMDX" + b[8:], "wrong magic bytes"),
    "newer_version": (lambda b: b[:8] + struct.pack("<I", 7) + b[12:], "format version 7 is newer"),
    "header_crc": (_header_crc, "header checksum mismatch"),
    "data_crc": (_data_crc, "data checksum mismatch"),
    "truncated_prefix": (lambda b: b[:15], "truncated"),
    "truncated_data": (lambda b: b[:-8], "truncated?"),
    "nan_array": (lambda b: _edit(b, _nan_in_alpha), 'array "alpha" holds a non-finite value'),
    "overlap": (lambda b: _edit(b, _overlap), "overlaps the previous array"),
    "gap": (lambda b: _edit(b, _gap), "leaves a gap before it"),
    "misaligned": (lambda b: _edit(b, _misaligned), 'array "alpha": offset'),
    "dtype": (lambda b: _edit(b, _dtype), 'array "alpha" has dtype "<f4"'),
    "window": (lambda b: _edit(b, _window), "scalars.window"),
    "motion": (lambda b: _edit(b, _motion), "motion.fps"),
    "huge_header": (
        lambda b: b[:12] + struct.pack("<Q", (64 << 20) + 1) + b[20:],
        "truncated or corrupt header",
    ),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_each_damage_is_an_input_error_naming_the_file_and_field(tmp_path, blob, damage):
    spoil, phrase = DAMAGE[damage]
    p = tmp_path / f"{damage}.gkpca"
    p.write_bytes(spoil(blob))
    for call in (lambda: _core.read_model_file(str(p)), lambda: gkpca.load(p)):
        with pytest.raises(InputError) as exc:
            call()
        msg = str(exc.value)
        assert f"{p}: not a valid gkpca model file" in msg and phrase in msg, msg
    with pytest.raises(
        InputError, match=f"src.gkpca: not a valid gkpca model file: .*{phrase[:12]}"
    ):
        _core.decode_model_file(spoil(blob), "src.gkpca")


def test_the_untouched_file_loads(blob):
    h, arrays = _core.decode_model_file(blob)
    assert json.loads(h)["estimator"] == "KernelPCADenoiser" and "alpha" in arrays


def test_the_writer_refuses_what_the_reader_would_refuse(tmp_path):
    ok = json.dumps({"estimator": "X", "params": {}, "scalars": {}})
    with pytest.raises(InputError, match='array "w" holds a non-finite value'):
        _core.encode_model_file(ok, {"w": np.array([1.0, np.inf])})
    with pytest.raises(InputError, match="not a JSON object"):
        _core.encode_model_file("[1]", {})
    with pytest.raises(InputError, match="motion.joint_names"):
        bad = {"estimator": "X", "params": {}, "scalars": {}, "motion": {"joint_names": [1]}}
        _core.encode_model_file(json.dumps(bad), {})
    with pytest.raises(InputError, match="params.preimage"):
        _core.encode_model_file(ok, {"preimage_beta": np.zeros((1, 1))})
    with pytest.raises(InputError, match='array "f" is not a float64 or int64'):
        _core.encode_model_file(ok, {"f": np.zeros(3, dtype=np.float32)})
    p = tmp_path / "never.gkpca"
    with pytest.raises(InputError):
        _core.write_model_file(str(p), ok, {"w": np.array([np.nan])})
    assert not p.exists()


def test_a_missing_file_is_an_input_error_naming_it(tmp_path):
    p = tmp_path / "nope.gkpca"
    with pytest.raises(OSError, match="nope.gkpca"):
        _core.read_model_file(str(p))
    with pytest.raises(InputError, match="nope.gkpca"):
        gkpca.load(p)


def test_old_files_from_the_python_writer_still_load(tmp_path):
    """A file assembled as the former Python writer did (sorted keys, version 1 and 2) loads
    into the same estimator."""
    est = KernelPCADenoiser(n_components=3).fit(np.random.default_rng(1).normal(size=(30, 2)))
    header, arrays = read_independently(gkpca._io.dumps(est))
    x = np.random.default_rng(2).normal(size=(5, 2))
    for version in (1, 2):
        p = Path(tmp_path / f"v{version}.gkpca")
        h = {k: header[k] for k in ("gkpca_version", "estimator", "params", "scalars", "format")}
        p.write_bytes(write_independently(h, arrays, version))
        np.testing.assert_array_equal(gkpca.load(p).denoise(x), est.denoise(x))
