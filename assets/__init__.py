"""MJCF robots and scenes shipped with safenav, located relative to this package (not the cwd)."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parent
SCENES_DIR = ROOT / "scenes"


def path(*parts: str) -> Path:
    """Absolute path of a file shipped under ``assets/``."""
    return ROOT.joinpath(*parts)


def scene_names() -> list[str]:
    """Names of the shipped scenes (``assets/scenes/<name>.xml``)."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.xml"))


def turtlebot3_burger() -> Path:
    """The TurtleBot3 Burger robot MJCF."""
    return path("turtlebot3", "burger.xml")


def heron() -> Path:
    """The aquatic drone (Heron-like twin-hull surface vehicle) MJCF."""
    return path("aquatic_drone", "heron.xml")
