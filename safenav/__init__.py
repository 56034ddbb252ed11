"""safenav: safe RL navigation with control barrier functions designed by probabilistic enumeration.

The layers are subpackages, imported on demand so that ``import safenav`` stays cheap
(the pytest plugin imports it in every test run of a user who has safenav installed):

- ``safenav.assets``: MJCF robots and scenes;
- ``safenav.tasks``: dm_control tasks, the registry, the Gymnasium adapter;
- ``safenav.agents``: scripted and trained policies, policy files, the zoo;
- ``safenav.safety``: the CBF-QP filter, NMPC and probabilistic enumeration;
- ``safenav.eval``: suites, the harness, records, reports and regression checks.

Beside them, what combines the layers: ``safenav.cli`` (the ``safenav`` command),
``safenav.training`` (training jobs) and ``safenav.unsafe_area_jobs`` (enumeration jobs).
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_LAYERS = ("assets", "tasks", "agents", "safety", "eval")


def __getattr__(name: str) -> Any:
    """Import a layer on first attribute access (``safenav.tasks.load(...)``)."""
    if name in _LAYERS:
        return importlib.import_module(f"safenav.{name}")
    raise AttributeError(f"module 'safenav' has no attribute {name!r}")


def __dir__() -> list[str]:
    """The layers beside the module's own names."""
    return sorted([*globals(), *_LAYERS])
