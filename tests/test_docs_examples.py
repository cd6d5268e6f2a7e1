"""The API reference builds without warnings, the README's links survive a package index, and
the examples and README snippets run on small data."""

from __future__ import annotations

import os
import re
import runpy
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
README = (REPO / "README.md").read_text(encoding="utf-8")


def _build_api():
    pytest.importorskip("pdoc")
    sys.path.insert(0, str(REPO / "docs"))
    try:
        import build_api
    finally:
        sys.path.remove(str(REPO / "docs"))
    return build_api


def test_the_api_reference_builds_without_warnings(tmp_path):
    build_api = _build_api()
    assert build_api.build(tmp_path) == []
    index = (tmp_path / "gkpca.html").read_text(encoding="utf-8")
    # the public API, with its numpydoc sections rendered
    assert "KernelPCADenoiser" in index and "make_denoise_scorer" in index
    assert "Parameters" in index and "Examples" in index
    assert (tmp_path / "gkpca" / "mocap.html").exists()
    assert (tmp_path / "gkpca" / "viz.html").exists()
    assert not (tmp_path / "gkpca" / "_base.html").exists()


def test_the_api_reference_build_fails_on_a_warning(tmp_path, monkeypatch):
    build_api = _build_api()
    pkg = tmp_path / "src" / "brokendocs"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text('"""A package."""\n')
    (pkg / "stale.py").write_text('"""A module."""\n\n__all__ = ["renamed_function"]\n')
    monkeypatch.syspath_prepend(str(tmp_path / "src"))
    monkeypatch.setattr(build_api, "PACKAGE", "brokendocs")
    problems = build_api.build(tmp_path / "out")
    assert any("renamed_function" in p for p in problems), problems
    # a module that does not import (a new package name: pdoc caches what it loaded)
    pkg2 = tmp_path / "src" / "brokendocs2"
    pkg2.mkdir()
    (pkg2 / "__init__.py").write_text('"""A package."""\n')
    (pkg2 / "uses.py").write_text('"""A module."""\nimport nonexistent_module_xyz\n')
    monkeypatch.setattr(build_api, "PACKAGE", "brokendocs2")
    problems = build_api.build(tmp_path / "out2")
    assert any("nonexistent_module_xyz" in p for p in problems), problems


def test_readme_links_and_images_are_absolute():
    targets = re.findall(r"!?\[[^\]]*\]\(([^)]+)\)", README)
    assert targets, "no links found"
    relative = [t for t in targets if not re.match(r"https?://", t)]
    assert not relative, f"relative links break on a package index: {relative}"
    assert "docs/mocap.md" in README.split("\n## Quick start\n", 1)[1].split("\n## ", 1)[0]
    assert README.split("\n## ", 1)[0].count("pip install gkpca") == 1


def _readme_blocks_after_quick_start() -> list[str]:
    rest = README.split("\n## Quick start\n", 1)[1].split("\n## ", 1)[1]
    return re.findall(r"```python\n(.*?)```", rest, flags=re.S)


def test_the_readme_scikit_learn_snippet_runs(tmp_path, monkeypatch, capsys):
    pytest.importorskip("sklearn")
    blocks = _readme_blocks_after_quick_start()
    assert blocks
    monkeypatch.chdir(tmp_path)
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})
    out = capsys.readouterr().out
    assert "kernelpcadenoiser__n_components" in out


def _example(name: str, argv: list[str], monkeypatch, tmp_path) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [name, *argv])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(REPO / "examples" / name), run_name="__main__")
    assert exc.value.code == 0


def test_example_clean_a_take(tmp_path, monkeypatch, capsys):
    _example("clean_a_take.py", ["--frames", "240", "-o", "out.bvh"], monkeypatch, tmp_path)
    out = capsys.readouterr().out
    noisy, denoised = (float(v) for v in re.findall(r"MSE (\d+\.\d+)", out))
    assert denoised < 0.2 * noisy
    from gkpca import mocap

    assert mocap.load(tmp_path / "out.bvh").n_frames == 240


def test_example_train_on_a_folder(tmp_path, monkeypatch, capsys):
    _example("train_on_a_folder.py", ["-o", "m.gkpca", "--method", "kpca"], monkeypatch, tmp_path)
    assert "from 3 files" in capsys.readouterr().out
    import gkpca

    assert gkpca.load(tmp_path / "m.gkpca").X_fit_.shape == (600, 111)


def test_example_train_on_a_folder_of_real_clips(tmp_path, monkeypatch, capsys, cmu_dir):
    folder = tmp_path / "clips"
    folder.mkdir()
    for name in ("35_01.bvh", "35_02.bvh"):
        os.symlink(cmu_dir / name, folder / name)
    _example("train_on_a_folder.py", [str(folder), "-o", "m.gkpca"], monkeypatch, tmp_path)
    assert "from 2 files" in capsys.readouterr().out


def test_example_sklearn_pipeline(tmp_path, monkeypatch, capsys):
    pytest.importorskip("sklearn")
    _example("sklearn_pipeline.py", [], monkeypatch, tmp_path)
    out = capsys.readouterr().out
    noisy = float(re.search(r"noisy MSE (\d+\.\d+)", out).group(1))
    piped = float(re.search(r"pipeline MSE (\d+\.\d+)", out).group(1))
    assert piped < 0.5 * noisy
    assert "best: {'kernelpcadenoiser__n_components':" in out
