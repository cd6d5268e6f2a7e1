"""Hardening: guards before large allocations, degenerate fits, model-file integrity, the
skeleton stored with a model, files the CLI reads, interrupted writes, hostile motion files."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

import gkpca
from gkpca import GreedyKernelPCADenoiser, InputError, KernelPCADenoiser, PCADenoiser, mocap
from gkpca._base import median_distance
from gkpca._skeleton_check import pose_joint_names
from gkpca.cli import main
from gkpca.mocap import MocapFormatError, bvh
from gkpca.mocap.asf import parse_amc, parse_asf
from mocap_helpers import TINY_ASF, TINY_BVH, tiny_amc_text, tiny_bvh_text

REPO = Path(__file__).resolve().parent.parent


def curve(n: int, d: int = 5, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    base = np.c_[np.cos(t), np.sin(t), np.cos(2 * t), np.sin(3 * t), np.cos(t) ** 2]
    mix = rng.normal(size=(5, d))
    return base @ mix + rng.normal(scale=0.01, size=(n, d))


# -- crashes and guards ---------------------------------------------------------------------


def test_pca_on_wide_samples_uses_the_gram_path_and_matches_numpy():
    X = curve(60, d=300, seed=1)  # windows of 40 frames: 21 samples of 12,000 values
    est = PCADenoiser(n_components=3, window=40).fit(X)
    W = np.lib.stride_tricks.sliding_window_view(X, (40, 300))[:, 0].reshape(21, -1)
    Wc = W - W.mean(axis=0)
    _, s, vt = np.linalg.svd(Wc, full_matrices=False)
    np.testing.assert_allclose(est.explained_variance_, s[:3] ** 2 / 20, rtol=1e-9)
    cos = np.abs(np.sum(est.components_ * vt[:3], axis=1))
    np.testing.assert_allclose(cos, 1.0, atol=1e-8)


def test_pca_gram_and_covariance_paths_agree():
    X = curve(40, d=30, seed=2)  # N > d: covariance; the transposed-size problem: Gram
    tall = PCADenoiser(n_components=4).fit(X)
    wide = PCADenoiser(n_components=4).fit(np.c_[X, np.zeros((40, 20))])  # d = 50 > N = 40
    np.testing.assert_allclose(tall.explained_variance_, wide.explained_variance_, rtol=1e-9)
    np.testing.assert_allclose(wide.components_[:, :30], tall.components_, atol=1e-8)
    np.testing.assert_allclose(wide.components_[:, 30:], 0.0, atol=1e-12)


def test_square_allocations_are_refused_against_the_memory_limit(monkeypatch):
    X = curve(400, seed=3)
    monkeypatch.setenv("GKPCA_MEMORY_LIMIT", "1000000")  # 1 MB: a 400 x 400 matrix is 1.3 MB
    with pytest.raises(InputError, match="GreedyKernelPCADenoiser"):
        KernelPCADenoiser(n_components=4).fit(X)
    with pytest.raises(InputError, match="400 x 400 Gram"):
        PCADenoiser(n_components=2).fit(np.repeat(X, 100, axis=1))
    with pytest.raises(InputError, match="memory|GB"):
        GreedyKernelPCADenoiser(n_components=3, sigma=0.01, n_basis=400, selection_tol=0.0).fit(X)
    PCADenoiser(n_components=2).fit(X[:40])  # small problems still run
    monkeypatch.delenv("GKPCA_MEMORY_LIMIT")
    KernelPCADenoiser(n_components=4).fit(X)


# -- degenerate fits ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "make, X",
    [
        (lambda: KernelPCADenoiser(n_components=1), curve(1)),
        (lambda: KernelPCADenoiser(n_components=2, sigma=1e300), curve(30)),
        (lambda: KernelPCADenoiser(n_components=2, sigma=1e-300), curve(30)),
        (lambda: KernelPCADenoiser(n_components=2), curve(30) * 1e198),
        (lambda: KernelPCADenoiser(n_components=2), curve(30) * 1e-200),
        (lambda: KernelPCADenoiser(n_components=1, window=30), curve(30)),
        (lambda: PCADenoiser(n_components=2), np.full((20, 4), 3.0)),
        (lambda: PCADenoiser(n_components=1, window=20), curve(20)),
        (lambda: GreedyKernelPCADenoiser(n_components=1), np.full((20, 4), 3.0)),
    ],
    ids=[
        "kpca-one-row",
        "sigma-1e300",
        "sigma-1e-300",
        "scaled-1e198",
        "scaled-1e-200",
        "window-equals-length",
        "pca-constant",
        "pca-window-equals-length",
        "gkpca-one-frame-basis",
    ],
)
def test_degenerate_fits_are_value_errors(make, X):
    with pytest.raises(ValueError) as info:
        make().fit(X)
    assert not isinstance(info.value, RuntimeError)
    assert len(str(info.value)) > 20


def test_median_distance_of_identical_rows_is_one():
    X = np.tile([[0.1, 123.456, -7.7e3]], (50, 1))
    assert median_distance(X) == 1.0
    # and scale-free: the median of a scaled set scales with it
    Y = curve(40)
    for s in (1e198, 1e-200):
        assert median_distance(Y * s) == pytest.approx(median_distance(Y) * s, rel=1e-9)


# -- model files --------------------------------------------------------------------------

PREFIX2 = struct.Struct("<8sIQI")


def parts(blob: bytes):
    magic, version, hlen, _ = PREFIX2.unpack_from(blob)
    header = json.loads(blob[24 : 24 + hlen])
    return version, header, bytearray(blob[24 + hlen :])


def join(header, data, version: int = 2, fix_header_crc: bool = True, old_crc: int = 0) -> bytes:
    header = dict(header, data_nbytes=len(data), data_crc32=zlib.crc32(bytes(data)))
    hb = json.dumps(header).encode()
    if version == 1:
        return struct.pack("<8sIQ", b"GKPCAMDL", 1, len(hb)) + hb + bytes(data)
    crc = zlib.crc32(hb) if fix_header_crc else old_crc
    return PREFIX2.pack(b"GKPCAMDL", version, len(hb), crc) + hb + bytes(data)


def saved(tmp_path, est, name="m.gkpca") -> tuple[Path, bytes]:
    p = tmp_path / name
    est.save(str(p))
    return p, p.read_bytes()


@pytest.fixture(scope="module")
def kpca():
    return KernelPCADenoiser(n_components=4, sigma=1.0).fit(curve(80))


def test_the_header_checksum_detects_tampering(tmp_path, kpca):
    _, blob = saved(tmp_path, kpca)
    v, header, data = parts(blob)
    assert v == 2
    header["params"]["max_iter"] = 3  # an edit the data checksum cannot see
    bad = join(header, data, fix_header_crc=False, old_crc=PREFIX2.unpack_from(blob)[3])
    with pytest.raises(InputError, match="header checksum"):
        gkpca._io.loads(bad, "m.gkpca")
    # version 1 files (no header checksum) still load and de-noise alike
    _, header, data = parts(blob)
    old = gkpca._io.loads(join(header, data, version=1))
    X = curve(10, seed=5)
    np.testing.assert_array_equal(old.denoise(X), kpca.denoise(X))


def test_overlapping_sections_are_refused(tmp_path, kpca):
    _, blob = saved(tmp_path, kpca)
    _, header, data = parts(blob)
    header["arrays"]["eigenvalues"]["offset"] = header["arrays"]["alpha"]["offset"]
    with pytest.raises(InputError, match="overlaps"):
        gkpca._io.loads(join(header, data))


def test_a_learned_preimage_needs_its_parameter(tmp_path):
    est = KernelPCADenoiser(n_components=4, sigma=1.0, preimage="learned").fit(curve(80))
    _, blob = saved(tmp_path, est)
    _, header, data = parts(blob)
    for params in ({}, {"n_components": 4}, dict(header["params"], preimage="fixed-point")):
        with pytest.raises(InputError, match="learned pre-image|n_components"):
            gkpca._io.loads(join(dict(header, params=params), data))
    with pytest.raises(InputError, match="params"):
        gkpca._io.loads(join(dict(header, params=[]), data))


def test_non_finite_output_is_an_error(tmp_path):
    est = PCADenoiser(n_components=2).fit(curve(40))
    _, blob = saved(tmp_path, est)
    _, header, data = parts(blob)
    off = header["arrays"]["mean"]["offset"]
    data[off : off + 8] = struct.pack("<d", 1.7e308)
    big = gkpca._io.loads(join(header, data))
    with pytest.raises(gkpca.NumericalError, match="non-finite"):
        big.denoise(curve(5) + 1.7e308)


def _mangled(header):
    yield "nesting", None
    h = json.loads(json.dumps(header))
    h["arrays"]["alpha"]["shape"] = [2**61 + 1, 1]
    yield "alpha", h
    h = json.loads(json.dumps(header))
    h["arrays"]["alpha"]["offset"] = 10**30
    yield "alpha", h
    h = json.loads(json.dumps(header))
    h["scalars"]["kernel_params"]["degree"] = 2**40
    yield "degree", h
    h = json.loads(json.dumps(header))
    h["scalars"]["window"] = "x"
    yield "window", h
    h = json.loads(json.dumps(header))
    h["params"]["max_iter"] = 10**30
    yield "max_iter", h
    h = json.loads(json.dumps(header))
    h["params"]["bogus"] = 1
    yield "bogus", h


def test_load_names_file_and_field_for_malformed_headers(tmp_path, kpca):
    _, blob = saved(tmp_path, kpca)
    _, header, data = parts(blob)
    for field, h in _mangled(header):
        if h is None:
            hb = b"[" * 100_000
            raw = PREFIX2.pack(b"GKPCAMDL", 2, len(hb), zlib.crc32(hb)) + hb
        else:
            raw = join(h, data)
        p = tmp_path / f"bad-{field}.gkpca"
        p.write_bytes(raw)
        with pytest.raises(InputError) as info:
            gkpca.load(p)
        msg = str(info.value)
        assert str(p) in msg and (field in msg or field == "nesting"), msg


# -- the skeleton stored with a model -------------------------------------------------------


def test_fit_stores_the_skeleton_and_denoise_refuses_another(tmp_path, capsys):
    (tmp_path / "a.bvh").write_text(tiny_bvh_text(60, seed=1))
    other = TINY_BVH.replace("shin", "shinX")  # same pose length, another joint name
    (tmp_path / "b.bvh").write_text(tiny_bvh_text(20, seed=2).replace("shin", "shinX"))
    assert "shinX" in other
    model = tmp_path / "m.gkpca"
    assert main(["-q", "fit", str(tmp_path / "a.bvh"), "-o", str(model), "--method", "pca"]) == 0
    info = gkpca.load(model).motion_info_
    assert "shin" in info["joint_names"] and info["fps"] > 0
    out = tmp_path / "out.bvh"
    args = ["-q", "denoise", str(tmp_path / "b.bvh"), "-m", str(model), "-o", str(out)]
    assert main(args) == 1
    assert "shinX" in capsys.readouterr().err
    assert not out.exists()
    assert main([*args, "--map-joints", "shinX=shin,shinX_End=shin_End"]) == 0
    out.unlink()
    assert main([*args, "--ignore-skeleton"]) == 0


def test_an_amc_take_written_as_bvh_keeps_the_skeleton_of_its_model(tmp_path, capsys):
    """An ASF's end sites are ``bone_end``, a BVH's ``parent_End``: `gkpca noise` of an AMC
    writes a BVH that `gkpca denoise` takes with the model fitted on the AMC (the names are
    compared without case)."""
    (tmp_path / "35.asf").write_text(TINY_ASF)
    (tmp_path / "35_01.amc").write_text(tiny_amc_text(60))
    model, noisy, out = tmp_path / "m.gkpca", tmp_path / "noisy.bvh", tmp_path / "out.bvh"
    fit = ["-q", "fit", str(tmp_path / "35_01.amc"), "-o", str(model), "--method", "pca"]
    assert main(fit) == 0
    assert "forearm_end" in gkpca.load(model).motion_info_["joint_names"]
    assert (
        main(["-q", "noise", str(tmp_path / "35_01.amc"), "--std", "0.01", "-o", str(noisy)]) == 0
    )
    assert "forearm_End" in pose_joint_names(mocap.load(noisy))
    assert main(["-q", "denoise", str(noisy), "-m", str(model), "-o", str(out)]) == 0
    assert out.exists(), capsys.readouterr().err


# -- files the CLI reads, interrupted writes --------------------------------------------------


def test_the_cli_never_overwrites_the_asf_beside_an_amc(tmp_path, capsys):
    (tmp_path / "35.asf").write_text(TINY_ASF)
    (tmp_path / "35_01.amc").write_text(tiny_amc_text(5))
    before = (tmp_path / "35.asf").read_bytes()
    args = [
        "-q",
        "noise",
        str(tmp_path / "35_01.amc"),
        "--std",
        "0.1",
        "-o",
        str(tmp_path / "35.asf"),
    ]
    assert main(args) == 1
    assert "overwrite" in capsys.readouterr().err
    assert (tmp_path / "35.asf").read_bytes() == before


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_a_write_leaves_no_temporary_file(tmp_path, sig):
    # the signal's default action, whatever the runner inherited (a shell's background job
    # starts with SIGINT ignored, and then the signal would never arrive)
    code = f"""
import os, signal, time
s = {int(sig)}
signal.signal(s, signal.default_int_handler if s == signal.SIGINT else signal.SIG_DFL)
from gkpca._fsutil import save_atomic
def write(t):
    t.write_text("partial")
    os.kill(os.getpid(), {int(sig)})
    time.sleep(5)
save_atomic(write, {str(tmp_path / "out.bvh")!r})
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60)
    assert r.returncode != 0
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# -- motion readers ---------------------------------------------------------------------------


def deep_bvh(levels: int) -> str:
    lines = [
        "HIERARCHY",
        "ROOT j0",
        "{",
        "OFFSET 0 0 0",
        "CHANNELS 3 Zrotation Yrotation Xrotation",
    ]
    for i in range(1, levels):
        lines += [f"JOINT j{i}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Yrotation Xrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * levels
    # the root turns between the frames: a static root would hand its role down the chain
    frames = [" ".join(["0"] * 3 * levels), " ".join(["5"] + ["0"] * (3 * levels - 1))]
    lines += ["MOTION", "Frames: 2", "Frame Time: 0.01"] + frames
    return "\n".join(lines) + "\n"


def test_deep_bvh_nesting_parses_and_writes(tmp_path):
    m = bvh.parse_bvh(deep_bvh(993))
    assert m.poses.shape == (2, 3 * 993)
    p = tmp_path / "deep.bvh"
    m.save(p)
    assert bvh.read_bvh(p, drop_reference_frame=False).poses.shape == m.poses.shape


def test_a_long_asf_chain_parses():
    n = 998
    bones = "".join(
        f" begin\n name b{i}\n direction 0 1 0\n length 1\n axis 0 0 0 XYZ\n dof rx\n end\n"
        for i in range(n)
    )
    hier = " root b0\n" + "".join(f" b{i} b{i + 1}\n" for i in range(n - 1))
    text = ":root\n order TX TY TZ RX RY RZ\n axis XYZ\n:bonedata\n" + bones
    asf = parse_asf(text + ":hierarchy\n begin\n" + hier + " end\n")
    amc = ":DEGREES\n1\nroot 0 0 0 0 0 0\n" + "".join(f"b{i} 1\n" for i in range(n))
    assert parse_amc(amc, asf).n_frames == 1


def test_symlink_loops_and_fifos_are_clean_errors(tmp_path):
    loop = tmp_path / "loop.bvh"
    loop.symlink_to(loop)
    with pytest.raises(MocapFormatError, match="loop.bvh"):
        bvh.read_bvh(loop)
    fifo = tmp_path / "pipe.bvh"
    os.mkfifo(fifo)
    code = (
        "from gkpca.mocap import bvh\n"
        f"try:\n bvh.read_bvh({str(fifo)!r})\nexcept ValueError as e:\n print(e)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "regular file" in r.stdout, r.stdout + r.stderr


@pytest.mark.parametrize("ch", ["\x0b", "\x0c", "\x1c", "\x85", "\u2028"])
def test_control_characters_do_not_shift_line_numbers(ch):
    lines = tiny_bvh_text(3).split("\n")
    lines[1] = lines[1] + " " + ch  # inside a line, before the error
    bad = next(i for i, s in enumerate(lines) if s.strip().startswith("Frame Time"))
    lines[bad] = "Frame Time: oops"
    with pytest.raises(MocapFormatError) as info:
        bvh.parse_bvh("\n".join(lines))
    assert info.value.line == bad + 1


def test_bom_empty_file_frame_time_and_huge_offsets(tmp_path):
    p = tmp_path / "bom.bvh"
    p.write_bytes(b"\xef\xbb\xbf" + tiny_bvh_text(3).encode())
    assert bvh.read_bvh(p, drop_reference_frame=False).n_frames == 3
    e = tmp_path / "empty.bvh"
    e.write_bytes(b"")
    with pytest.raises(MocapFormatError) as info:
        bvh.read_bvh(e)
    assert info.value.line == 1
    text = tiny_bvh_text(3)
    lines = text.split("\n")
    k = next(i for i, s in enumerate(lines) if s.strip().startswith("Frame Time"))
    lines[k] = "Frame Time: 1e-320"
    with pytest.raises(MocapFormatError, match="frame time"):
        bvh.parse_bvh("\n".join(lines))
    off = next(i for i, s in enumerate(lines) if "OFFSET" in s and i > 3)
    lines[k] = "Frame Time: 0.01"
    lines[off] = "OFFSET 1e308 1e308 1e308"
    try:
        m = bvh.parse_bvh("\n".join(lines))
    except MocapFormatError as err:
        assert err.line == off + 1
    else:
        assert np.isfinite(m.poses).all()


def test_an_oversized_file_is_refused_before_it_is_read(tmp_path):
    p = tmp_path / "huge.bvh"
    with open(p, "wb") as fh:
        fh.truncate(1 << 30)  # 1 GiB, sparse
    t = time.monotonic()
    with pytest.raises(MocapFormatError, match="limit"):
        bvh.read_bvh(p)
    assert time.monotonic() - t < 2.0
