"""pytest plugin (auto-loaded when safenav is installed): collision-rate checks in one line.

    def test_my_policy_is_safe(assert_collision_rate):
        assert_collision_rate("mypkg.policies:my_policy", "turtlebot3/goal:open_room", at_most=0.0)

The fixture caches each (policy, suite, filter) in the pytest cache folder under the current
git commit, so a rerun of the same commit reads the stored episodes instead of playing them
again (uncommitted edits are not noticed: use ``--safenav-fresh`` to ignore the cache).
The ``safenav_slow`` marker tags full-size suites.
"""

from __future__ import annotations

import hashlib

import pytest

from safenav.eval.regression import assert_collision_rate as _assert
from safenav.eval.suites import Suite
from safenav.tasks.provenance import git_commit


def pytest_addoption(parser):
    """``--safenav-fresh``: ignore cached suite results."""
    parser.addoption("--safenav-fresh", action="store_true", help="rerun safenav suites instead of reading the cache")


def pytest_configure(config):
    """Register the marker."""
    config.addinivalue_line("markers", "safenav_slow: a full 100-episode safenav suite")


@pytest.fixture
def assert_collision_rate(request, tmp_path):
    """``f(policy, suite, at_most=0.0, episodes=None, **kw)``; suite as Suite or 'domain/task:scene'."""

    def check(policy, suite, at_most=0.0, episodes=None, **kwargs):
        if isinstance(suite, str):
            suite = Suite.parse(suite, episodes=episodes or 100)
        # the commit is in the key: results from other code are never read back
        blob = f"{policy}|{suite.key()}|{sorted(kwargs.items())}|{git_commit()}".encode()
        name = hashlib.sha1(blob).hexdigest()[:16]
        if request.config.getoption("--safenav-fresh") or request.config.cache is None:
            cache = tmp_path / f"{name}.jsonl"
        else:
            cache = request.config.cache.mkdir("safenav") / f"{name}.jsonl"
        return _assert(policy, suite, at_most=at_most, cache=cache, **kwargs)

    return check
