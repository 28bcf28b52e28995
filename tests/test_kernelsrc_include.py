"""kernelsrc.read expands `#include "x"` lines (paths relative to the kernels root): recursively,
each file once, a missing file named with the file that includes it, GLSL's #version kept first;
the build caches hash the expanded text, so an edit to an included file rebuilds."""

from __future__ import annotations

import pytest

from gpgpu.backends import kernelsrc


@pytest.fixture
def tree(tmp_path):
    (tmp_path / "shared").mkdir()
    (tmp_path / "w").mkdir()
    (tmp_path / "shared" / "a.cl").write_text('#include "shared/b.cl"\nint a;\n')
    (tmp_path / "shared" / "b.cl").write_text("int b;\n")
    (tmp_path / "w" / "w.cl").write_text('int before;\n#include "shared/a.cl"\n'
                                         '  #  include "shared/b.cl"\nint after;\n')
    (tmp_path / "w" / "w.comp").write_text('#version 430\n#include "shared/b.cl"\nvoid main() {}\n')
    (tmp_path / "w" / "bad.cl").write_text('#include "shared/missing.cl"\n')
    (tmp_path / "w" / "loop.cl").write_text('#include "w/loop.cl"\nint x;\n')
    kernelsrc.set_root(tmp_path)
    yield tmp_path
    kernelsrc.set_root(None)


def code(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln and not ln.startswith("//")]


def test_include_recursive_and_once(tree):
    assert code(kernelsrc.read("w/w.cl")) == ["int before;", "int b;", "int a;", "int after;"]


def test_glsl_version_stays_first(tree):
    text = kernelsrc.read("w/w.comp")
    assert text.splitlines()[0] == "#version 430"
    assert code(text) == ["#version 430", "int b;", "void main() {}"]
    with_defines = kernelsrc.glsl_with_defines(text, [("X", "1")])
    assert with_defines.splitlines()[:2] == ["#version 430", "#define X 1"]


def test_missing_include_names_the_including_file(tree):
    with pytest.raises(FileNotFoundError, match=r"w/bad\.cl.*shared/missing\.cl"):
        kernelsrc.read("w/bad.cl")


def test_self_include_is_dropped(tree):
    assert code(kernelsrc.read("w/loop.cl")) == ["int x;"]


def test_included_edit_changes_the_source(tree):
    before = kernelsrc.read("w/w.cl")
    (tree / "shared" / "b.cl").write_text("int b2;\n")
    assert kernelsrc.read("w/w.cl") != before


def test_real_kernels_include_the_shared_grid():
    kernelsrc.set_root(None)
    for name in ("particles/particles.cl", "particles/particles.comp"):
        text = kernelsrc.read(name)
        assert not any(ln.lstrip().startswith("#include") for ln in text.splitlines())
        assert "grid_rank" in text or "KERNEL_RANK" in text
    assert kernelsrc.read("particles/particles.comp").startswith("#version")
