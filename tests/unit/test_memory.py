"""``chaintension.memory``: NumPy's huge-page advice turned off only where the kernel stalls."""

from __future__ import annotations

import pytest

from chaintension import memory


@pytest.fixture
def calls(monkeypatch):
    seen = []
    monkeypatch.setattr(memory, "_numpy_setter", lambda: seen.append)
    monkeypatch.delenv("NUMPY_MADVISE_HUGEPAGE", raising=False)
    return seen


@pytest.mark.parametrize(("text", "expected"), [
    ("always defer defer+madvise [madvise] never\n", True),
    ("always defer [defer+madvise] madvise never\n", True),
    ("[always] defer defer+madvise madvise never\n", True),
    ("always [defer] defer+madvise madvise never\n", False),
    ("always defer defer+madvise madvise [never]\n", False),
    ("no brackets here\n", False),
])
def test_turned_off_only_for_stalling_defrag_modes(tmp_path, calls, text, expected):
    path = tmp_path / "defrag"
    path.write_text(text)
    assert memory.avoid_hugepage_stalls(defrag_path=path) is expected
    assert calls == ([False] if expected else [])


def test_no_kernel_setting_changes_nothing(tmp_path, calls):
    assert memory.avoid_hugepage_stalls(defrag_path=tmp_path / "missing") is False
    assert calls == []


def test_the_users_environment_variable_wins(tmp_path, calls, monkeypatch):
    path = tmp_path / "defrag"
    path.write_text("always defer defer+madvise [madvise] never\n")
    monkeypatch.setenv("NUMPY_MADVISE_HUGEPAGE", "1")
    assert memory.avoid_hugepage_stalls(defrag_path=path) is False
    assert calls == []


def test_this_numpy_has_the_switch():
    assert memory._numpy_setter() is not None
