"""Every Python snippet in the README and docs/ runs as written; the docs cite only the project."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```python\n(.*?)^```", re.S | re.M)


def snippets() -> list[tuple[str, str]]:
    """``(id, code)`` of every python block (a pytest fixture's test is compiled, not run)."""
    out = []
    for path in DOCS:
        for k, match in enumerate(FENCE.finditer(path.read_text())):
            out.append((f"{path.relative_to(ROOT)}#{k}", match.group(1)))
    return out


@pytest.mark.parametrize("name, code", snippets(), ids=[n for n, _ in snippets()])
def test_snippet_runs(name, code, tmp_path):
    if re.match(r"def test_\w+\(assert_collision_rate", code.lstrip()):
        compile(code, name, "exec")  # a test for a user's suite: tests/test_plugin.py runs one
        return
    env = {**os.environ, "MPLBACKEND": "Agg"}
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, f"{name} failed:\n{code}\n{out.stderr[-3000:]}"


def test_docs_cite_nothing_outside_the_project():
    text = "\n".join(p.read_text() for p in DOCS)
    outside = ("design" + "-notes", ".." + "/shared")  # spelt apart so this file names neither
    assert not [word for word in outside if word in text]
    for link in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):  # relative links resolve inside the repo
        if "://" in link:
            continue
        assert any((base / link).exists() for base in (ROOT, ROOT / "docs")), link
