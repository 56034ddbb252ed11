"""The installed package: one import name, ``safenav``, holding its extensions and data."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAYERS = ("assets", "tasks", "agents", "safety", "eval")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel built from this checkout (no build isolation: the build needs no network)."""
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(ROOT)],
        check=True,
        capture_output=True,
        timeout=600,
    )
    (path,) = out.glob("safenav-*.whl")
    return path


def test_the_wheels_only_top_level_name_is_safenav(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith((".dist-info", ".data"))}
    assert top == {"safenav"}
    for layer in LAYERS:
        assert f"safenav/{layer}/__init__.py" in names
    tasks_ext = ("tasks/_hotpath", "tasks/_hydro")
    for ext in tasks_ext + ("safety/_nmpc", "safety/_cbfqp", "safety/_follower", "safety/_backup"):
        assert any(n.startswith(f"safenav/{ext}.") and n.endswith(".so") for n in names), ext
    for data in (
        "assets/turtlebot3/burger.xml",
        "assets/aquatic_drone/heron.xml",
        "assets/scenes/open_room.xml",
        "safety/property_examples/turtlebot3.json",
        "safety/property_examples/aquatic_drone.json",
    ):
        assert f"safenav/{data}" in names
    assert "safenav/agents/zoo/README.md" in names
    shipped = sorted(p.relative_to(ROOT / "agents").as_posix() for p in (ROOT / "agents" / "zoo").rglob("*.pt"))
    assert all(f"safenav/agents/{p}" in names for p in shipped)
    (entry_points,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    text = zipfile.ZipFile(wheel).read(entry_points).decode()
    assert "safenav = safenav.cli:main" in text and "safenav = safenav.eval.pytest_plugin" in text


def test_the_wheel_runs_on_its_own(wheel, tmp_path):
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    script = (
        "import safenav, safenav.tasks as t\n"
        f"assert safenav.__file__.startswith({str(target)!r}), safenav.__file__\n"
        "env = t.load('aquatic_drone', 'monitoring', task_kwargs={'scene': 'lake_buoys', 'random': 0})\n"
        "env.reset(); env.step([0.5, 0.0])\n"
        "env = t.load('turtlebot3', 'goal', task_kwargs={'random': 0})\n"
        "env.reset(); env.step([0.1, 0.0]); print('ok')\n"
    )
    env = {**os.environ, "PYTHONPATH": str(target)}
    out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_no_module_imports_a_layer_outside_the_namespace():
    offenders = []
    for folder in (*LAYERS, "safenav", "benchmarks", "tests"):
        for path in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                offenders += [f"{path.relative_to(ROOT)}:{node.lineno} {n}" for n in names if n.split(".")[0] in LAYERS]
    assert offenders == []
