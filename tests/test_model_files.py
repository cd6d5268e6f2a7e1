"""Model files shared by Python and Rust.

Python saves, the Rust example ``denoise`` (rust/gkpca/examples/denoise.rs) loads and
de-noises: the result must match Python's ``est.denoise`` to 1e-9. The Rust example ``fit``
writes files that Python loads. Damaged files fail with the same clear error in both.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pytest

import gkpca
from gkpca import GreedyKernelPCADenoiser, InputError, KernelPCADenoiser, PCADenoiser

REPO = Path(__file__).resolve().parent.parent
PREFIX = struct.Struct("<8sIQI")  # format 2: magic, version, header length, header CRC-32


def _pack(magic, version, hb: bytes) -> bytes:
    """The prefix and header of a file of format ``version`` (1: no header checksum)."""
    if version == 1:
        return struct.pack("<8sIQ", magic, version, len(hb)) + hb
    return PREFIX.pack(magic, version, len(hb), zlib.crc32(hb)) + hb


TOL = 1e-9


@pytest.fixture(scope="module")
def bins() -> dict[str, Path]:
    """Builds the Rust examples (a no-op when they are up to date) and returns their paths."""
    cargo = shutil.which("cargo")
    if cargo is None:
        pytest.skip("cargo is not installed: the Rust examples cannot be built")
    cmd = [cargo, "build", "--release", "--quiet", "-p", "gkpca", "--example", "denoise"]
    cmd += ["--example", "fit"]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, f"cargo build of the examples failed:\n{r.stderr}"
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    if not target.is_absolute():
        target = REPO / target
    out = {name: target / "release" / "examples" / name for name in ("denoise", "fit")}
    for p in out.values():
        assert p.is_file(), f"{p} was not built"
    return out


def curve(n: int, seed: int, noise: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    X = np.c_[np.cos(t), np.sin(t), np.cos(2 * t), 0.5 * np.sin(3 * t), 0.3 * np.cos(t) ** 2]
    return X + rng.normal(scale=noise, size=X.shape)


X_TRAIN = curve(300, 0, 0.02)
X_NOISY = curve(250, 1, 0.15)

ESTIMATORS = {
    "pca": lambda: PCADenoiser(n_components=3),
    "kpca": lambda: KernelPCADenoiser(n_components=8),
    "kpca_nearest": lambda: KernelPCADenoiser(
        n_components=5, sigma=0.8, init="nearest", max_iter=30, tol=1e-5, n_jobs=2
    ),
    "kpca_linear": lambda: KernelPCADenoiser(n_components=3, kernel="linear"),
    "greedy": lambda: GreedyKernelPCADenoiser(
        n_components=8, random_state=np.random.default_rng(5), preimage_tol=1e-6
    ),
    "greedy_nystrom": lambda: GreedyKernelPCADenoiser(
        n_components=6, basis="nystrom", selection="rpcholesky", random_state=3, fraction=0.2
    ),
}


def run_denoise(bins, model, inp, out) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(bins["denoise"]), str(model), str(inp), str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )


def rust_matches_python(bins, tmp_path, est, name: str) -> np.ndarray:
    """Saves the fitted ``est``, de-noises X_NOISY with the Rust example, checks it against
    Python's result (shape, dtype, TOL) and returns Python's."""
    est.save(tmp_path / "m.gkpca")
    np.save(tmp_path / "in.npy", X_NOISY)
    r = run_denoise(bins, tmp_path / "m.gkpca", tmp_path / "in.npy", tmp_path / "out.npy")
    assert r.returncode == 0, r.stderr
    Z_rust = np.load(tmp_path / "out.npy")
    Z_py = est.denoise(X_NOISY)
    assert Z_rust.shape == Z_py.shape == X_NOISY.shape and Z_rust.dtype == np.float64
    diff = float(np.max(np.abs(Z_rust - Z_py)))
    assert diff <= TOL, f"{name}: max |Rust - Python| = {diff:.3g}"
    return Z_py


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_python_file_denoised_by_rust(bins, tmp_path, name):
    Z_py = rust_matches_python(bins, tmp_path, ESTIMATORS[name]().fit(X_TRAIN), name)
    # the de-noising did something: the test cannot pass on a copy of the input
    assert float(np.max(np.abs(Z_py - X_NOISY))) > 1e-3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.npy", "m.gkpca", "out.npy"]


def test_fortran_order_and_big_endian_inputs(bins, tmp_path):
    est = KernelPCADenoiser(n_components=6).fit(X_TRAIN)
    est.save(tmp_path / "m.gkpca")
    want = est.denoise(X_NOISY)
    for tag, arr in [
        ("f", np.asfortranarray(X_NOISY)),
        ("be", X_NOISY.astype(">f8")),
    ]:
        np.save(tmp_path / f"{tag}.npy", arr)
        r = run_denoise(bins, tmp_path / "m.gkpca", tmp_path / f"{tag}.npy", tmp_path / "o.npy")
        assert r.returncode == 0, r.stderr
        assert float(np.max(np.abs(np.load(tmp_path / "o.npy") - want))) <= TOL, tag


@pytest.mark.parametrize(
    ("kind", "make"),
    [
        ("pca", lambda: PCADenoiser(n_components=4)),
        ("kpca", lambda: KernelPCADenoiser(n_components=7, sigma=0.9)),
        ("greedy", lambda: GreedyKernelPCADenoiser(n_components=7, sigma=0.9, random_state=11)),
    ],
)
def test_rust_file_loaded_by_python(bins, tmp_path, kind, make):
    np.save(tmp_path / "train.npy", X_TRAIN)
    ref = make().fit(X_TRAIN)
    cmd = [str(bins["fit"]), kind, str(tmp_path / "train.npy"), str(tmp_path / "r.gkpca")]
    cmd += ["--n-components", str(ref.n_components), "--sigma", "0.9", "--seed", "11"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    est = gkpca.load(tmp_path / "r.gkpca")
    assert type(est) is type(ref)
    # Same engine, same data and settings: the same fitted arrays and the same de-noising.
    for attr in ("mean_", "components_", "X_fit_", "alphas_", "eigenvalues_", "basis_indices_"):
        if hasattr(ref, attr):
            np.testing.assert_allclose(getattr(est, attr), getattr(ref, attr), rtol=0, atol=1e-12)
    diff = float(np.max(np.abs(est.denoise(X_NOISY) - ref.denoise(X_NOISY))))
    assert diff <= TOL
    # Python re-saves the Rust-written model and Rust reads it back.
    est.save(tmp_path / "again.gkpca")
    np.save(tmp_path / "in.npy", X_NOISY)
    r = run_denoise(bins, tmp_path / "again.gkpca", tmp_path / "in.npy", tmp_path / "o.npy")
    assert r.returncode == 0, r.stderr
    assert float(np.max(np.abs(np.load(tmp_path / "o.npy") - est.denoise(X_NOISY)))) <= TOL


# --------------------------------------------------------------------------------------------
# damaged files: the same clear error in both languages
# --------------------------------------------------------------------------------------------
def _parts(blob: bytes):
    magic, version, hlen, _ = PREFIX.unpack_from(blob)
    header = json.loads(blob[PREFIX.size : PREFIX.size + hlen])
    return magic, version, header, bytearray(blob[PREFIX.size + hlen :])


def _join(magic, version, header, data) -> bytes:
    header = dict(header, data_crc32=zlib.crc32(bytes(data)), data_nbytes=len(data))
    hb = json.dumps(header).encode()
    return _pack(magic, version, hb) + bytes(data)


def _truncated(blob):
    return blob[: len(blob) - 100]


def _tampered(blob):
    b = bytearray(blob)
    b[-50] ^= 0x04
    return bytes(b)


def _future(blob):
    m, _, h, d = _parts(blob)
    return _join(m, 3, h, d)


def _magic(blob):
    return b"NOTGKPCA" + blob[8:]


def _json(blob):
    m, v, _, d = _parts(blob)
    hb = b'{"format": "gkpca-model", '
    return _pack(m, v, hb) + bytes(d)


def _nonfinite(blob):
    m, v, h, d = _parts(blob)
    off = h["arrays"]["alpha"]["offset"]
    d[off : off + 8] = struct.pack("<d", float("inf"))
    return _join(m, v, h, d)


def _shape(blob):
    m, v, h, d = _parts(blob)
    h["arrays"]["alpha"]["shape"] = [10**6, 10**6]
    return _join(m, v, h, d)


def _estimator(blob):
    m, v, h, d = _parts(blob)
    h["estimator"] = "subprocess.Popen"
    return _join(m, v, h, d)


DAMAGE = {
    "truncated": (_truncated, "truncated"),
    "tampered": (_tampered, "checksum mismatch"),
    "future_version": (_future, "format version 3 is newer than this gkpca supports"),
    "magic": (_magic, "wrong magic bytes"),
    "json": (_json, "not valid JSON"),
    "non_finite": (_nonfinite, "non-finite"),
    "shape": (_shape, "past the end of the data section"),
    "estimator": (_estimator, "unknown estimator"),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_damaged_file_fails_in_both_languages(bins, tmp_path, damage):
    spoil, phrase = DAMAGE[damage]
    KernelPCADenoiser(n_components=6).fit(X_TRAIN).save(tmp_path / "ok.gkpca")
    bad = tmp_path / "bad.gkpca"
    bad.write_bytes(spoil((tmp_path / "ok.gkpca").read_bytes()))
    with pytest.raises(InputError) as exc:
        gkpca.load(bad)
    assert phrase in str(exc.value) and str(bad) in str(exc.value), str(exc.value)
    np.save(tmp_path / "in.npy", X_NOISY)
    r = run_denoise(bins, bad, tmp_path / "in.npy", tmp_path / "out.npy")
    assert r.returncode == 1
    assert phrase in r.stderr and str(bad) in r.stderr, r.stderr
    assert "panicked" not in r.stderr
    assert not (tmp_path / "out.npy").exists()


def test_the_binary_never_overwrites_its_input(bins, tmp_path):
    PCADenoiser(n_components=2).fit(X_TRAIN).save(tmp_path / "m.gkpca")
    np.save(tmp_path / "in.npy", X_NOISY)
    before = (tmp_path / "in.npy").read_bytes()
    os.link(tmp_path / "in.npy", tmp_path / "alias.npy")
    for out in ["in.npy", "./in.npy", "alias.npy"]:
        r = subprocess.run(
            [str(bins["denoise"]), "m.gkpca", "in.npy", out],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 1 and "is the input file" in r.stderr, (out, r.stderr)
    assert (tmp_path / "in.npy").read_bytes() == before


def test_the_binary_rejects_bad_inputs(bins, tmp_path):
    PCADenoiser(n_components=2).fit(X_TRAIN).save(tmp_path / "m.gkpca")
    cases = {
        "f4.npy": (X_NOISY.astype(np.float32), "float64"),
        "vec.npy": (X_NOISY[:, 0].copy(), "2-D"),
        "narrow.npy": (X_NOISY[:, :3].copy(), "values per pose"),
    }
    for name, (arr, phrase) in cases.items():
        np.save(tmp_path / name, arr)
        r = run_denoise(bins, tmp_path / "m.gkpca", tmp_path / name, tmp_path / "o.npy")
        assert r.returncode == 1 and phrase in r.stderr, (name, r.stderr)
    (tmp_path / "junk.npy").write_bytes(b"\x93NUMPY\x01\x00\xff\x00{")
    r = run_denoise(bins, tmp_path / "m.gkpca", tmp_path / "junk.npy", tmp_path / "o.npy")
    assert r.returncode == 1 and "truncated header" in r.stderr, r.stderr
    r = run_denoise(bins, tmp_path / "missing.gkpca", tmp_path / "f4.npy", tmp_path / "o.npy")
    assert r.returncode == 1 and "missing.gkpca" in r.stderr
    r = subprocess.run([str(bins["denoise"])], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "usage" in r.stderr
    assert not (tmp_path / "o.npy").exists()


def test_generator_random_state_is_saved_as_the_seed(tmp_path):
    est = GreedyKernelPCADenoiser(n_components=4, random_state=np.random.default_rng(9))
    est.fit(X_TRAIN).save(tmp_path / "g.gkpca")
    back = gkpca.load(tmp_path / "g.gkpca")
    assert back.random_state == est.seed_
    refit = GreedyKernelPCADenoiser(**back.get_params()).fit(X_TRAIN)
    np.testing.assert_array_equal(refit.basis_indices_, est.basis_indices_)


def test_numpy_scalar_params_are_saved_and_others_refused(tmp_path):
    est = KernelPCADenoiser(n_components=np.int64(4), sigma=np.float64(0.7)).fit(X_TRAIN)
    est.save(tmp_path / "k.gkpca")
    back = gkpca.load(tmp_path / "k.gkpca")
    assert back.n_components == 4 and type(back.n_components) is int
    est.set_params(sigma=[0.7])  # not a JSON scalar: refused, nothing written
    with pytest.raises(InputError, match="sigma"):
        est.save(tmp_path / "bad.gkpca")
    assert not (tmp_path / "bad.gkpca").exists()


WINDOWED = {
    "pca_w3": lambda: PCADenoiser(n_components=3, window=3),
    "kpca_w3": lambda: KernelPCADenoiser(n_components=8, window=3),
    "kpca_w3_learned": lambda: KernelPCADenoiser(
        n_components=8, window=3, preimage="learned", preimage_alpha=1e-3
    ),
    "kpca_w3_kwok_tsang": lambda: KernelPCADenoiser(
        n_components=8, window=3, preimage="kwok-tsang", n_neighbors=12
    ),
    "kpca_w3_regularised": lambda: KernelPCADenoiser(
        n_components=8, window=3, preimage_lambda=0.05, init="kwok-tsang", n_neighbors=6
    ),
    "kpca_learned": lambda: KernelPCADenoiser(n_components=8, preimage="learned"),
    "kpca_kwok_tsang": lambda: KernelPCADenoiser(n_components=8, preimage="kwok-tsang"),
    "kpca_regularised": lambda: KernelPCADenoiser(n_components=8, preimage_lambda=0.1),
    "greedy_w3_learned": lambda: GreedyKernelPCADenoiser(
        n_components=6, window=3, preimage="learned", random_state=1, fraction=0.3
    ),
    "greedy_w3_kwok_tsang": lambda: GreedyKernelPCADenoiser(
        n_components=6, window=3, preimage="kwok-tsang", random_state=2, fraction=0.3
    ),
    "greedy_regularised": lambda: GreedyKernelPCADenoiser(
        n_components=6, preimage_lambda=0.05, random_state=3, fraction=0.3
    ),
}


@pytest.mark.parametrize("name", list(WINDOWED))
def test_windows_and_every_preimage_denoised_by_rust(bins, tmp_path, name):
    """A model saved with a temporal window and/or another pre-image de-noises in the Rust
    example exactly as in Python (and not as the per-frame seed's fixed point would)."""
    est = WINDOWED[name]().fit(X_TRAIN)
    Z_py = rust_matches_python(bins, tmp_path, est, name)
    seed = {"window": 1, "preimage": "fixed-point", "preimage_lambda": 0.0, "init": "input"}
    params = est.get_params()
    plain = type(est)(**{**params, **{k: v for k, v in seed.items() if k in params}})
    Z_plain = plain.fit(X_TRAIN).denoise(X_NOISY)
    assert float(np.max(np.abs(Z_py - Z_plain))) > 1e-6  # the setting mattered


@pytest.mark.parametrize(
    ("key", "value"),
    [("preimage", "spline"), ("init", "random"), ("preimage_lambda", -1.0)],
)
def test_settings_rust_does_not_know_are_refused_by_name(bins, tmp_path, key, value):
    """A file whose settings the Rust ``Model`` does not know (edited by hand: Python would
    not write them) fails there by name, never gives a different answer."""
    KernelPCADenoiser(n_components=6).fit(X_TRAIN).save(tmp_path / "ok.gkpca")
    m, v, h, d = _parts((tmp_path / "ok.gkpca").read_bytes())
    h["params"][key] = value
    (tmp_path / "m.gkpca").write_bytes(_join(m, v, h, d))
    np.save(tmp_path / "in.npy", X_NOISY)
    r = run_denoise(bins, tmp_path / "m.gkpca", tmp_path / "in.npy", tmp_path / "out.npy")
    assert r.returncode == 1 and key in r.stderr, r.stderr
    assert "panicked" not in r.stderr
    assert not (tmp_path / "out.npy").exists()


def test_a_windowed_model_needs_window_frames_in_rust(bins, tmp_path):
    KernelPCADenoiser(n_components=6, window=5).fit(X_TRAIN).save(tmp_path / "m.gkpca")
    np.save(tmp_path / "in.npy", X_NOISY[:4])
    r = run_denoise(bins, tmp_path / "m.gkpca", tmp_path / "in.npy", tmp_path / "out.npy")
    assert r.returncode == 1 and "window" in r.stderr, r.stderr
    assert not (tmp_path / "out.npy").exists()
