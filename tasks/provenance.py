"""Where results come from: the installed safenav version and the git commit of the source."""

from __future__ import annotations

import subprocess
from importlib import metadata
from pathlib import Path


def git_commit() -> str | None:
    """The commit of the checkout this package runs from, or None outside git."""
    try:
        root = Path(__file__).resolve().parent.parent
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def version() -> str:
    """The installed distribution's version."""
    try:
        return metadata.version("safenav")
    except metadata.PackageNotFoundError:
        return "unknown"


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes: names an input file (areas, unsafe pairs) in a results header."""
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
