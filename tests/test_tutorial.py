"""docs/tutorial.md runs as written: its python blocks, in order, in one namespace."""

from __future__ import annotations

import re
from pathlib import Path

DOC = Path(__file__).resolve().parent.parent / "docs" / "tutorial.md"


def blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_tutorial_runs(tmp_path, capsys):
    code = blocks(DOC.read_text())
    assert len(code) >= 8
    ns = {"WORK": str(tmp_path)}
    for k, block in enumerate(code):
        try:
            exec(compile(block, f"{DOC.name} block {k + 1}", "exec"), ns)
        except Exception as exc:  # name the block that failed
            raise AssertionError(f"docs/tutorial.md python block {k + 1} failed:\n{block}") from exc
    out = capsys.readouterr().out
    assert "dz/df" in out and "focal" in out
