"""(g) Every bad input raises its documented error, naming the parameter or shape; model files,
pickling and the scikit-learn protocol."""

from __future__ import annotations

import json
import os
import pickle
import signal
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

import gkpca
from gkpca import InputError, KernelPCADenoiser, NotFittedError, PCADenoiser, _core

RNG = np.random.default_rng(0)
X = RNG.normal(size=(20, 3))
Y = RNG.normal(size=(6, 3))


def kpca(**kw):
    kw.setdefault("n_components", 4)
    return KernelPCADenoiser(**kw)


def fitted(kind="kpca"):
    return (kpca() if kind == "kpca" else PCADenoiser(n_components=2)).fit(X)


# The input-taking methods of a fitted estimator.
def _methods(kind):
    est = fitted(kind)
    calls = {
        "denoise": lambda A: est.denoise(A),
        "transform": lambda A: est.transform(A),
        "score_noisy": lambda A: est.score(A, np.zeros_like(A, dtype=float)),
        "score_clean": lambda A: est.score(np.zeros_like(A, dtype=float), A),
    }
    if kind == "kpca":
        calls["expansion"] = lambda A: est.expansion(A)
        calls["feature_space_error"] = lambda A: est.feature_space_error(A)
    return calls


ENTRY_POINTS = [
    ("fit", k, lambda A, k=k: (kpca() if k == "kpca" else PCADenoiser()).fit(A))
    for k in ("kpca", "pca")
]
ENTRY_POINTS += [(name, kind, f) for kind in ("kpca", "pca") for name, f in _methods(kind).items()]
IDS = [f"{kind}.{name}" for name, kind, _ in ENTRY_POINTS]


# --------------------------------------------------------------------------------------------
# bad arrays
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize(("name", "kind", "call"), ENTRY_POINTS, ids=IDS)
def test_non_finite_names_row_and_column(name, kind, call, value):
    A = (X if name == "fit" else Y).copy()
    A[4, 2] = value
    if name == "denoise" and np.isnan(value):
        # NaN marks a missing value there: filled from the learned motion (tests/test_gaps.py)
        Z = call(A)
        assert np.all(np.isfinite(Z)) and Z.shape == A.shape
        return
    with pytest.raises(InputError, match=r"row 4, column 2") as exc:
        call(A)
    assert "non-finite" in str(exc.value)


@pytest.mark.parametrize(
    "shape", [(), (3,), (2, 3, 3), (1, 1, 1, 3)], ids=["0-D", "1-D", "3-D", "4-D"]
)
@pytest.mark.parametrize(("name", "kind", "call"), ENTRY_POINTS, ids=IDS)
def test_ndim_not_two(name, kind, call, shape):
    with pytest.raises(InputError, match=r"2-D") as exc:
        call(np.ones(shape))
    assert str(shape) in str(exc.value)


@pytest.mark.parametrize(("name", "kind", "call"), ENTRY_POINTS, ids=IDS)
def test_zero_rows_and_zero_columns(name, kind, call):
    with pytest.raises(InputError, match=r"no rows") as exc:
        call(np.zeros((0, 3)))
    assert "(0, 3)" in str(exc.value)
    with pytest.raises(InputError, match=r"(no columns|values per pose)"):
        call(np.zeros((4, 0)))


@pytest.mark.parametrize(
    ("name", "kind", "call"), [e for e in ENTRY_POINTS if e[0] != "fit"], ids=IDS[2:]
)
def test_feature_count_unlike_fit(name, kind, call):
    with pytest.raises(InputError) as exc:
        call(np.zeros((5, 4)))
    msg = str(exc.value)
    assert "(5, 4)" in msg and "3" in msg


BAD_DTYPES = {
    "str": np.array([["a", "b", "c"]] * 5),
    "bytes": np.array([[b"1", b"2", b"3"]] * 5),
    "object": np.array([[1.0, {"a": 1}, 3.0]] * 5, dtype=object),
    "object-str": np.array([[1.0, "x", 3.0]] * 5, dtype=object),
    "complex": np.ones((5, 3), dtype=complex),
    "datetime": np.array([["2020-01-01"] * 3] * 5, dtype="datetime64[D]"),
    "list-of-str": [["1", "2", "3"]] * 5,
}


@pytest.mark.parametrize("bad", list(BAD_DTYPES), ids=list(BAD_DTYPES))
@pytest.mark.parametrize(("name", "kind", "call"), ENTRY_POINTS, ids=IDS)
def test_non_numeric_dtype(name, kind, call, bad):
    with pytest.raises(InputError, match=r"real numbers") as exc:
        call(BAD_DTYPES[bad])
    assert "dtype" in str(exc.value)


def test_integer_and_bool_input_is_accepted_as_float():
    Xi = np.arange(30).reshape(10, 3) % 7
    a = kpca(n_components=3).fit(Xi).denoise(Xi[:2])
    b = kpca(n_components=3).fit(Xi.astype(float)).denoise(Xi[:2].astype(float))
    np.testing.assert_array_equal(a, b)
    PCADenoiser(n_components=1).fit(np.eye(3, dtype=bool))


# --------------------------------------------------------------------------------------------
# bad parameters
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [0, -1, len(X) + 1, 2.5, "3", True, np.float64(3.0)])
def test_kpca_n_components_out_of_range(value):
    with pytest.raises(InputError, match="n_components"):
        kpca(n_components=value).fit(X)


@pytest.mark.parametrize("value", [0, -1, 4, 2.5, "2", True])
def test_pca_n_components_out_of_range(value):
    # X is 20 x 3: at most min(N, d) = 3 axes
    with pytest.raises(InputError, match="n_components"):
        PCADenoiser(n_components=value).fit(X)


def test_n_components_bounds_are_inclusive():
    assert kpca(n_components=len(X)).fit(X).n_components_ <= len(X)
    assert kpca(n_components=1).fit(X).n_components_ == 1
    assert PCADenoiser(n_components=3).fit(X).n_components_ == 3


def test_feature_space_error_n_components_checked():
    est = fitted()
    with pytest.raises(InputError, match="n_components"):
        est.feature_space_error(Y, n_components=est.n_components_ + 1)
    with pytest.raises(InputError, match="n_components"):
        est.feature_space_error(Y, n_components=-1)


@pytest.mark.parametrize("value", [0.0, -1.0, np.nan, np.inf, -np.inf, "1.0", True])
def test_sigma_invalid(value):
    with pytest.raises(InputError, match="sigma"):
        kpca(sigma=value).fit(X)


@pytest.mark.parametrize("value", [0, -3, 1.5, "10"])
def test_max_iter_invalid_at_fit_and_at_denoise(value):
    with pytest.raises(InputError, match="max_iter"):
        kpca(max_iter=value).fit(X)
    est = fitted().set_params(max_iter=value)
    with pytest.raises(InputError, match="max_iter"):
        est.denoise(Y)


@pytest.mark.parametrize("value", [-1e-9, -1.0, np.nan, np.inf])
def test_tol_invalid(value):
    with pytest.raises(InputError, match="tol"):
        kpca(tol=value).fit(X)
    with pytest.raises(InputError, match="tol"):
        fitted().set_params(tol=value).denoise(Y)


@pytest.mark.parametrize(
    ("param", "value"),
    [
        ("kernel", "sigmoid"),
        ("kernel", None),
        ("init", "random"),
        ("eigen_solver", "qr"),
        ("n_jobs", 0),
        ("n_jobs", -2),
        ("n_jobs", 1.5),
        ("degree", 0),
        ("gamma", 0.0),
        ("gamma", np.nan),
        ("coef0", -1.0),
    ],
)
def test_unknown_choice_or_bad_option_names_parameter(param, value):
    kw = {"kernel": "polynomial"} if param in ("degree", "gamma", "coef0") else {}
    kw[param] = value
    with pytest.raises(InputError, match=param) as exc:
        kpca(**kw).fit(X)
    assert repr(value) in str(exc.value) or str(value) in str(exc.value)


def test_init_and_n_jobs_checked_at_denoise_too():
    est = fitted()
    with pytest.raises(InputError, match="init"):
        est.set_params(init="middle").denoise(Y)
    est.set_params(init="input", n_jobs=0)
    for method in (est.denoise, est.transform, est.expansion, est.feature_space_error):
        with pytest.raises(InputError, match="n_jobs"):
            method(Y)


def test_engine_rejects_bad_input_directly():
    """The Rust engine validates too (no panic): same errors without the Python layer."""
    A = X.copy()
    A[1, 0] = np.nan
    with pytest.raises(InputError, match=r"row 1, column 0"):
        _core.gram(A)
    with pytest.raises(InputError, match="sigma"):
        _core.gram(X, sigma=0.0)
    with pytest.raises(InputError, match="kernel"):
        _core.kernel_block(X, X, kernel="sigmoid")
    with pytest.raises(InputError, match=r"\(6, 2\)"):
        _core.kernel_block(X, Y[:, :2])
    with pytest.raises(InputError, match="n_components"):
        _core.KernelPcaModel.fit(X, 0)
    with pytest.raises(InputError, match="n_jobs"):
        _core.gram(X, n_jobs=0)


# --------------------------------------------------------------------------------------------
# not fitted, unsupported
# --------------------------------------------------------------------------------------------
NOT_FITTED = [(KernelPCADenoiser, m) for m in ("expansion", "feature_space_error")] + [
    (make, m)
    for make in (KernelPCADenoiser, PCADenoiser)
    for m in ("denoise", "transform", "score", "save")
]


@pytest.mark.parametrize(
    ("make", "method"), NOT_FITTED, ids=[f"{m.__name__}.{f}" for m, f in NOT_FITTED]
)
def test_not_fitted(make, method, tmp_path):
    est = make()
    args = {"score": (Y, Y), "save": (tmp_path / "m.gkpca",)}.get(method, (Y,))
    with pytest.raises(NotFittedError, match="not fitted") as exc:
        getattr(est, method)(*args)
    assert isinstance(exc.value, ValueError) and isinstance(exc.value, AttributeError)
    assert not (tmp_path / "m.gkpca").exists()
    assert not hasattr(est, "n_features_in_")


def test_polynomial_kernel_transforms_but_does_not_denoise():
    est = kpca(kernel="polynomial", degree=2).fit(X)
    assert est.transform(Y).shape == (len(Y), est.n_components_)
    with pytest.raises(InputError, match="polynomial"):
        est.denoise(Y)


# --------------------------------------------------------------------------------------------
# model files
# --------------------------------------------------------------------------------------------
PREFIX = struct.Struct("<8sIQI")  # format 2: magic, version, header length, header CRC-32


def _pack(magic, version, hb: bytes) -> bytes:
    """The prefix and header of a file of format ``version`` (1: no header checksum)."""
    if version == 1:
        return struct.pack("<8sIQ", magic, version, len(hb)) + hb
    return PREFIX.pack(magic, version, len(hb), zlib.crc32(hb)) + hb


@pytest.fixture(params=["kpca", "pca"])
def saved(request, tmp_path):
    est = fitted(request.param)
    path = tmp_path / "model.gkpca"
    est.save(path)
    return est, path


def _parts(blob):
    magic, version, hlen, _ = PREFIX.unpack_from(blob)
    header = json.loads(blob[PREFIX.size : PREFIX.size + hlen])
    return magic, version, header, bytearray(blob[PREFIX.size + hlen :])


def _assemble(magic, version, header, data, fix_crc=True):
    if fix_crc:
        header = dict(header, data_crc32=zlib.crc32(bytes(data)), data_nbytes=len(data))
    hb = json.dumps(header, sort_keys=True).encode()
    return _pack(magic, version, hb) + bytes(data)


def _load_fails(path, blob, pattern):
    path.write_bytes(blob)
    with pytest.raises(InputError, match=pattern) as exc:
        gkpca.load(path)
    assert str(path) in str(exc.value), "the error must name the file"
    return str(exc.value)


def test_round_trip_identical(saved):
    est, path = saved
    back = gkpca.load(path)
    assert type(back) is type(est)
    assert back.get_params() == est.get_params()
    for name, value in vars(est).items():
        if name.endswith("_") and isinstance(value, np.ndarray):
            assert np.array_equal(getattr(back, name), value), name
    assert np.array_equal(back.denoise(Y), est.denoise(Y))
    assert np.array_equal(back.transform(Y), est.transform(Y))


@pytest.mark.parametrize("where", ["prefix", "header", "data", "last_byte"])
def test_truncated_file(saved, where):
    _, path = saved
    blob = path.read_bytes()
    _, _, header, data = _parts(blob)
    cut = {
        "prefix": 10,
        "header": PREFIX.size + 5,
        "data": len(blob) - len(data) // 2,
        "last_byte": len(blob) - 1,
    }[where]
    _load_fails(path, blob[:cut], "truncated")


def test_empty_file(saved):
    _, path = saved
    _load_fails(path, b"", "truncated")


def test_tampered_data_byte(saved):
    _, path = saved
    blob = bytearray(path.read_bytes())
    blob[-20] ^= 0x01
    _load_fails(path, bytes(blob), "checksum")


def test_tampered_header(saved):
    _, path = saved
    magic, version, header, data = _parts(path.read_bytes())
    header["estimator"] = "os.system"
    _load_fails(path, _assemble(magic, version, header, data), "unknown estimator")
    hb = b"{not json"
    _load_fails(path, _pack(magic, version, hb) + bytes(data), "JSON")


def test_wrong_magic(saved):
    _, path = saved
    blob = path.read_bytes()
    _load_fails(path, b"NOTGKPCA" + blob[8:], "magic")
    _load_fails(path, b"\x89PNG\r\n\x1a\n" + blob[8:], "magic")


def test_future_version(saved):
    _, path = saved
    blob = bytearray(path.read_bytes())
    struct.pack_into("<I", blob, 8, 99)
    msg = _load_fails(path, bytes(blob), "version")
    assert "99" in msg
    struct.pack_into("<I", blob, 8, 0)
    _load_fails(path, bytes(blob), "version")


@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_array(saved, value):
    """A NaN written into an array with a correct checksum: the finiteness check catches it."""
    est, path = saved
    magic, version, header, data = _parts(path.read_bytes())
    name = next(iter(header["arrays"]))
    off = header["arrays"][name]["offset"]
    data[off : off + 8] = struct.pack("<d", value)
    _load_fails(path, _assemble(magic, version, header, data), "non-finite")


def test_inconsistent_shapes(saved):
    est, path = saved
    magic, version, header, data = _parts(path.read_bytes())
    name = next(iter(header["arrays"]))
    header["arrays"][name]["shape"] = [10**6, 10**6]
    _load_fails(path, _assemble(magic, version, header, data), "past the end")
    magic, version, header, data = _parts(path.read_bytes())
    # a well-formed file whose arrays disagree with each other
    arrays = header["arrays"]
    last = max(arrays, key=lambda k: arrays[k]["offset"])
    arrays[last]["shape"] = [arrays[last]["shape"][0] - 1, *arrays[last]["shape"][1:]]
    _load_fails(path, _assemble(magic, version, header, data), "not a valid gkpca model file")


def test_missing_file_names_it(tmp_path):
    p = tmp_path / "nope.gkpca"
    with pytest.raises(InputError) as exc:
        gkpca.load(p)
    assert str(p) in str(exc.value)


def _listing(folder: Path) -> list[str]:
    return sorted(os.listdir(folder))


def test_save_is_atomic_and_leaves_no_temp_files(tmp_path):
    est = fitted()
    path = tmp_path / "m.gkpca"
    est.save(path)
    gkpca.save(est, str(path))  # overwrite, through the function and a str path
    assert _listing(tmp_path) == ["m.gkpca"]
    before = path.read_bytes()

    # a failure while writing (the file size limit, as a full disk would): the old file is
    # intact and no temporary file remains
    code = f"""
import resource, signal, numpy as np, gkpca
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
est = gkpca.KernelPCADenoiser(n_components=2).fit(np.random.default_rng(0).normal(size=(300, 4)))
resource.setrlimit(resource.RLIMIT_FSIZE, (4096, resource.RLIM_INFINITY))
try:
    est.save({str(path)!r})
except OSError as e:
    print("refused:", e)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "refused:" in r.stdout and "cannot write" in r.stdout, r
    assert str(path) in r.stdout
    assert path.read_bytes() == before
    assert _listing(tmp_path) == ["m.gkpca"]
    assert type(gkpca.load(path)) is KernelPCADenoiser

    # the target is a directory: the rename fails, nothing is left behind
    (tmp_path / "dir.gkpca").mkdir()
    with pytest.raises(OSError):
        est.save(tmp_path / "dir.gkpca")
    assert _listing(tmp_path) == ["dir.gkpca", "m.gkpca"]
    assert _listing(tmp_path / "dir.gkpca") == []


def test_sigterm_during_a_model_save_leaves_the_old_file_and_no_temporary_one(tmp_path):
    path = tmp_path / "m.gkpca"
    fitted().save(path)
    before = path.read_bytes()
    # the write is cut by SIGTERM half-way (default action, whatever the runner inherited)
    code = f"""
import os, pathlib, signal, time, numpy as np, gkpca
signal.signal(signal.SIGTERM, signal.SIG_DFL)
est = gkpca.PCADenoiser(n_components=1).fit(np.eye(3))
def cut(self, data):
    with open(self, "wb") as fh:
        fh.write(data[:10])
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(5)
pathlib.Path.write_bytes = cut
est.save({str(path)!r})
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == -signal.SIGTERM, r
    assert _listing(tmp_path) == ["m.gkpca"]
    assert path.read_bytes() == before


def test_save_rejects_foreign_objects(tmp_path):
    class Other:
        pass

    with pytest.raises(InputError, match="Other"):
        gkpca.save(Other(), tmp_path / "x.gkpca")
    assert _listing(tmp_path) == []


# --------------------------------------------------------------------------------------------
# pickle, parameters, scikit-learn
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "make",
    [
        lambda: kpca(),
        lambda: kpca(kernel="linear", n_components=2),
        lambda: kpca(init="nearest", sigma=1.5, tol=1e-5),
        lambda: PCADenoiser(n_components=2),
    ],
)
def test_pickle_round_trip_identical(make):
    est = make().fit(X)
    back = pickle.loads(pickle.dumps(est))
    assert type(back) is type(est)
    assert back.get_params() == est.get_params()
    assert np.array_equal(back.denoise(Y), est.denoise(Y))
    assert np.array_equal(back.transform(Y), est.transform(Y))
    unfitted = pickle.loads(pickle.dumps(make()))
    assert unfitted.get_params() == make().get_params()
    with pytest.raises(NotFittedError):
        unfitted.denoise(Y)


def test_get_params_set_params():
    est = KernelPCADenoiser(n_components=5, sigma=2.0, n_jobs=1)
    p = est.get_params()
    assert set(p) == {
        "n_components", "sigma", "kernel", "degree", "gamma", "coef0",
        "max_iter", "tol", "init", "eigen_solver", "n_jobs",
        "preimage", "preimage_lambda", "n_neighbors", "preimage_sigma", "preimage_alpha", "window",
    }  # fmt: skip
    assert p["n_components"] == 5 and p["sigma"] == 2.0 and p["n_jobs"] == 1
    assert est.set_params(n_components=3, tol=1e-3) is est
    assert est.n_components == 3 and est.tol == 1e-3
    with pytest.raises(InputError, match="bogus"):
        est.set_params(bogus=1)
    assert PCADenoiser(n_components=2).get_params() == {"n_components": 2, "window": 1}
    # __init__ only stores: invalid values are accepted until fit
    KernelPCADenoiser(n_components=-5, sigma=-1, kernel="nope")
    assert "sigma=2.0" in repr(KernelPCADenoiser(sigma=2.0))


def test_sklearn_clone():
    pytest.importorskip("sklearn")
    from sklearn.base import clone

    est = kpca(sigma=1.5, n_jobs=1).fit(X)
    c = clone(est)
    assert c.get_params() == est.get_params()
    assert not hasattr(c, "alphas_")
    c.fit(X)
    assert np.array_equal(c.denoise(Y), est.denoise(Y))
    assert clone(PCADenoiser(n_components=2)).get_params() == {"n_components": 2, "window": 1}


@pytest.mark.parametrize("make", [lambda: PCADenoiser(), lambda: KernelPCADenoiser(sigma=3.0)])
def test_sklearn_grid_search_over_n_components(make):
    pytest.importorskip("sklearn")
    from sklearn.model_selection import GridSearchCV, KFold

    rng = np.random.default_rng(1)
    latent = rng.normal(size=(60, 2))
    clean = latent @ rng.normal(size=(2, 5))  # rank 2
    noisy = clean + 0.3 * rng.normal(size=clean.shape)
    grid = [1, 2, 4]
    cv = KFold(3, shuffle=True, random_state=0)
    search = GridSearchCV(make(), {"n_components": grid}, cv=cv).fit(noisy, clean)
    # the same numbers by hand: fit(noisy, clean) trains on the clean training folds, and
    # each candidate is scored de-noising the noisy test fold against the clean one
    manual = []
    for k in grid:
        scores = []
        for tr, te in cv.split(noisy):
            est = make().set_params(n_components=k).fit(clean[tr])
            err = np.mean(np.sum((est.denoise(noisy[te]) - clean[te]) ** 2, axis=1))
            scores.append(-err)
        manual.append(np.mean(scores))
    np.testing.assert_allclose(search.cv_results_["mean_test_score"], manual, rtol=1e-12)
    assert search.best_params_ == {"n_components": grid[int(np.argmax(manual))]}
    if isinstance(search.best_estimator_, PCADenoiser):
        assert search.best_params_ == {"n_components": 2}  # the true rank wins for PCA
