"""The README's Python section runs as written (so it cannot rot)."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib

README = Path(__file__).resolve().parents[2] / "README.md"


def python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_the_readme_has_a_python_section():
    blocks = python_blocks(README.read_text())
    assert len(blocks) == 1
    assert "estimate_from_data" in blocks[0]


def test_the_readme_python_section_runs(tmp_path, monkeypatch, capsys):
    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)
    (code,) = python_blocks(README.read_text())
    exec(compile(code, str(README), "exec"), {"__name__": "readme"})
    assert "ErrorSummary(146 contact points" in capsys.readouterr().out
    assert (tmp_path / "estimate.png").stat().st_size > 10_000
