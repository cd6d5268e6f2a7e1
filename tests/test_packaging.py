"""Packaging: ``make wheel`` (the release build: ``maturin build --release --zig
--compatibility manylinux2014 --strip``) gives an abi3 ``manylinux_2_17`` wheel that
``auditwheel show`` accepts, that carries the LICENSE, and that installs into a fresh virtual
environment with numpy as its only runtime dependency, where the README's quick start runs
verbatim; ``maturin sdist`` holds both crates and Cargo.lock and builds a wheel too.

Slow (a few minutes on a cold target dir): the builds reuse the repository's ``target`` folder
(``CARGO_TARGET_DIR``), so nothing is compiled twice. numpy is installed into the fresh
environment from PyPI, or from ``$GKPCA_WHEELHOUSE`` (a folder of wheels, ``--find-links``)
when that is set.
"""

from __future__ import annotations

import email.parser
import os
import re
import shutil
import subprocess
import sys
import tarfile
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
pytestmark = pytest.mark.slow


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["CARGO_TARGET_DIR"] = os.environ.get("CARGO_TARGET_DIR", str(REPO / "target"))
    env["PIP_DISABLE_PIP_VERSION_CHECK"] = "1"
    return env


def _run(cmd, timeout=600, **kw) -> subprocess.CompletedProcess[str]:
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, timeout=timeout, **kw)
    assert r.returncode == 0, f"{cmd} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}"
    return r


@pytest.fixture(scope="module")
def build_env() -> dict[str, str]:
    try:
        import maturin  # noqa: F401
    except ImportError:
        pytest.skip("maturin is not installed in this environment (pip install maturin)")
    if shutil.which("cargo") is None:
        pytest.skip("cargo is not installed")
    return _env()


def readme_quick_start() -> str:
    """The python block of the README's "Quick start" section, verbatim."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    section = text.split("\n## Quick start\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1, "the quick start must hold exactly one python block"
    return blocks[0]


@pytest.fixture(scope="module")
def wheel(build_env, tmp_path_factory) -> Path:
    try:
        import ziglang  # noqa: F401
    except ImportError:
        pytest.skip("ziglang is not installed (make tools installs it)")
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    out = tmp_path_factory.mktemp("wheel")
    t0 = time.perf_counter()
    # the Makefile's release build; -o: never remake the venv from inside a test
    venv = Path(sys.prefix)
    _run(
        ["make", "-s", "wheel", f"WHEEL_DIR={out}", f"VENV={venv}"]
        + ["-o", venv / ".deps-stamp", "-o", venv / ".tools-stamp"],
        cwd=REPO,
        env=build_env,
        timeout=1800,
    )
    print(f"make wheel: {time.perf_counter() - t0:.1f} s")
    wheels = list(out.glob("gkpca-*.whl"))
    assert len(wheels) == 1, wheels
    return wheels[0]


def _metadata(whl: Path):
    with zipfile.ZipFile(whl) as z:
        name = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        wheel_info = next(n for n in z.namelist() if n.endswith(".dist-info/WHEEL"))
        parser = email.parser.Parser()
        return (
            parser.parsestr(z.read(name).decode()),
            parser.parsestr(z.read(wheel_info).decode()),
            z.namelist(),
        )


def test_the_release_wheel_is_manylinux2014_stripped_and_auditwheel_accepts_it(wheel, build_env):
    assert "-cp310-abi3-" in wheel.name and "manylinux_2_17_x86_64" in wheel.name, wheel.name
    auditwheel = Path(sys.executable).parent / "auditwheel"
    if not auditwheel.exists():
        pytest.skip("auditwheel is not installed (make tools installs it)")
    r = _run([auditwheel, "show", wheel], env=build_env, timeout=300)
    text = " ".join(r.stdout.split())
    print(text)
    assert 'consistent with the following platform tag: "manylinux_2_17_x86_64"' in text, text
    # stripped: no symbol table and no debug sections in the extension
    from io import BytesIO

    from elftools.elf.elffile import ELFFile  # pyelftools: auditwheel's own ELF reader

    with zipfile.ZipFile(wheel) as z:
        lib = next(n for n in z.namelist() if n.startswith("gkpca/_core."))
        sections = {sec.name for sec in ELFFile(BytesIO(z.read(lib))).iter_sections()}
    assert ".text" in sections
    assert not {".symtab", ".debug_info", ".debug_line"} & sections, sorted(sections)


def test_the_wheel_ships_the_license(wheel):
    meta, _, names = _metadata(wheel)
    licenses = [n for n in names if n.endswith("/LICENSE") and ".dist-info/" in n]
    assert licenses, names
    with zipfile.ZipFile(wheel) as z:
        text = z.read(licenses[0]).decode()
    assert text == (REPO / "LICENSE").read_text()
    assert "MIT License" in text and "gkpca developers" in text
    assert meta.get("License-Expression") == "MIT" or meta.get("License") == "MIT"


def test_the_wheel_is_abi3_with_numpy_its_only_dependency(wheel):
    meta, info, names = _metadata(wheel)
    assert "-cp310-abi3-" in wheel.name, wheel.name
    assert all("cp310-abi3" in tag for tag in info.get_all("Tag")), info.get_all("Tag")
    runtime = [r for r in meta.get_all("Requires-Dist") if "extra ==" not in r]
    assert [r.replace(" ", "") for r in runtime] == ["numpy>=1.22"], runtime
    assert meta["Requires-Python"] == ">=3.10"
    assert "gkpca/_core.abi3.so" in names or any(n.endswith("_core.pyd") for n in names), names
    assert "gkpca/py.typed" in names and "gkpca/_core.pyi" in names


CHECK = r"""
import importlib.metadata as md, json, sys
from pathlib import Path
import numpy as np
import gkpca

assert Path(gkpca.__file__).resolve().is_relative_to(Path(sys.prefix).resolve()), gkpca.__file__
dists = sorted(d.metadata["Name"].lower() for d in md.distributions())
reqs = [r for r in (md.requires("gkpca") or []) if "extra ==" not in r]
X = np.load(sys.argv[1])
noisy = np.load(sys.argv[2])
out = {}
for name, est in [
    ("pca", gkpca.PCADenoiser(n_components=3)),
    ("kpca", gkpca.KernelPCADenoiser(n_components=8, n_jobs=2)),
    ("greedy", gkpca.GreedyKernelPCADenoiser(n_components=8, random_state=0)),
]:
    Z = est.fit(X).denoise(noisy)
    est.save(f"{name}.gkpca")
    assert np.array_equal(gkpca.load(f"{name}.gkpca").denoise(noisy), Z)
    np.save(f"{name}.npy", Z)
print(json.dumps({"dists": dists, "reqs": reqs}))
"""


def test_the_wheel_works_in_a_fresh_venv(wheel, build_env, tmp_path):
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", venv], timeout=300)
    cfg = (venv / "pyvenv.cfg").read_text()
    assert "include-system-site-packages = false" in cfg
    py = venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    links = os.environ.get("GKPCA_WHEELHOUSE")
    extra = ["--find-links", links] if links else []
    _run([py, "-m", "pip", "install", "-q", wheel, *extra], timeout=600, env=build_env)

    rng = np.random.default_rng(0)
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    X = np.c_[np.cos(t), np.sin(t), np.cos(2 * t), 0.4 * np.sin(3 * t)]
    noisy = X + rng.normal(scale=0.1, size=X.shape)
    np.save(tmp_path / "x.npy", X)
    np.save(tmp_path / "noisy.npy", noisy)
    (tmp_path / "check.py").write_text(CHECK)
    env = {k: v for k, v in build_env.items() if k != "VIRTUAL_ENV"}
    r = _run([py, "check.py", "x.npy", "noisy.npy"], cwd=tmp_path, env=env, timeout=300)
    import json

    info = json.loads(r.stdout.strip().splitlines()[-1])
    assert [q.replace(" ", "") for q in info["reqs"]] == ["numpy>=1.22"]
    # nothing but gkpca and numpy beyond the venv's own installers
    assert set(info["dists"]) - {"pip", "setuptools", "wheel"} == {"gkpca", "numpy"}, info
    # The installed package computes what this checkout does.
    import gkpca

    for name, est in [
        ("pca", gkpca.PCADenoiser(n_components=3)),
        ("kpca", gkpca.KernelPCADenoiser(n_components=8)),
        ("greedy", gkpca.GreedyKernelPCADenoiser(n_components=8, random_state=0)),
    ]:
        got = np.load(tmp_path / f"{name}.npy")
        assert np.max(np.abs(got - est.fit(X).denoise(noisy))) <= 1e-9, name
        # and a model saved by the installed package loads here
        assert type(gkpca.load(tmp_path / f"{name}.gkpca")) is type(est)
    # the console script is installed and runs
    cli = venv / ("Scripts/gkpca.exe" if os.name == "nt" else "bin/gkpca")
    r = _run([cli, "--help"], cwd=tmp_path, env=env, timeout=120)
    assert "usage" in r.stdout.lower()
    r = _run([cli, "--version"], cwd=tmp_path, env=env, timeout=120)
    assert r.stdout.strip() == f"gkpca {gkpca.__version__}"

    # the README's quick start, verbatim, in the fresh environment
    run_dir = tmp_path / "quick-start"
    run_dir.mkdir()
    (run_dir / "quick_start.py").write_text(readme_quick_start())
    t0 = time.perf_counter()
    r = _run([py, "quick_start.py"], cwd=run_dir, env=env, timeout=300)
    print(f"quick start in the fresh venv: {time.perf_counter() - t0:.1f} s\n{r.stdout}")
    noisy, denoised = (float(v) for v in re.findall(r"MSE (\d+\.\d+)", r.stdout))
    assert denoised < 0.2 * noisy, r.stdout
    lines = r.stdout.splitlines()
    assert len(lines) == 3 and len(lines[2]) < 200, r.stdout  # a short summary, not arrays
    assert lines[2].startswith(("DenoiseInfo(", "MotionDenoiseInfo(")) or "480" in lines[2]
    assert (run_dir / "walk-denoised.bvh").stat().st_size > 0
    assert gkpca.load(run_dir / "walk.gkpca").n_features_in_ == 111


def test_the_sdist_has_both_crates_and_builds(build_env, tmp_path):
    _run([Path(sys.executable).parent / "maturin", "sdist", "-o", tmp_path], cwd=REPO)
    (sdist,) = tmp_path.glob("gkpca-*.tar.gz")
    with tarfile.open(sdist) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    for need in [
        "Cargo.lock",
        "Cargo.toml",
        "pyproject.toml",
        "README.md",
        "rust/gkpca/Cargo.toml",
        "rust/gkpca/README.md",
        "rust/gkpca/src/lib.rs",
        "rust/gkpca/src/model/mod.rs",
        "rust/gkpca/examples/denoise.rs",
        "rust/gkpca-python/Cargo.toml",
        "rust/gkpca-python/src/lib.rs",
        "python/gkpca/__init__.py",
        "python/gkpca/_io.py",
    ]:
        assert need in names, f"{need} is missing from the sdist"
    assert not any(n.endswith((".so", ".pyd")) for n in names), "a built library in the sdist"
    assert not any(n.startswith(("target/", ".venv/")) for n in names)
    out = tmp_path / "from-sdist"
    _run(
        [sys.executable, "-m", "pip", "wheel", sdist, "-w", out, "--no-deps"]
        + ["--no-build-isolation", "-q"],
        cwd=tmp_path,
        env=build_env,
        timeout=900,
    )
    (whl,) = out.glob("gkpca-*.whl")
    assert "-cp310-abi3-" in whl.name
    with zipfile.ZipFile(whl) as z:
        lib = [i for i in z.infolist() if i.filename.startswith("gkpca/_core.")]
    assert lib and lib[0].file_size > 100_000, "the wheel built from the sdist has no engine"
