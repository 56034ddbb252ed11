"""The pytest plugin as a user meets it: free when unused, and a cache that notices edits."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap


def run_pytest(folder, *args: str) -> subprocess.CompletedProcess:
    """A user's own pytest run in ``folder`` (safenav installed, so its plugin loads)."""
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", *args], cwd=folder, env=env, capture_output=True, text=True, timeout=300
    )


def test_the_plugin_costs_an_unrelated_test_run_nothing(tmp_path):
    (tmp_path / "test_unrelated.py").write_text(
        textwrap.dedent(
            """
            import os, sys

            def test_nothing_of_safenav_was_loaded(request):
                assert request.config.pluginmanager.has_plugin("safenav")  # the plugin is there...
                heavy = [m for m in ("mujoco", "dm_control", "gymnasium", "torch", "safenav.tasks") if m in sys.modules]
                assert heavy == []  # ...and imported none of the stack
                assert "MUJOCO_GL" not in os.environ
            """
        )
    )
    out = run_pytest(tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr


POLICY = """
import numpy as np

LOG = {log!r}

def policy(observation):
    with open(LOG, "a") as f:
        f.write("x")
    return np.array([{speed}, 0.0])
"""

USER_TEST = """
def test_my_policy(assert_collision_rate):
    assert_collision_rate("mypolicy:policy", "turtlebot3/goal:open_room", at_most=1.0, episodes=1, filtered=False)
"""


def test_the_cache_is_read_back_until_the_policy_changes(tmp_path):
    log = tmp_path / "calls.txt"
    (tmp_path / "mypolicy.py").write_text(POLICY.format(log=str(log), speed=0.1))
    (tmp_path / "test_user.py").write_text(USER_TEST)

    def calls_of_one_run() -> int:
        before = log.stat().st_size if log.exists() else 0
        out = run_pytest(tmp_path)
        assert out.returncode == 0, out.stdout + out.stderr
        return (log.stat().st_size if log.exists() else 0) - before

    assert calls_of_one_run() > 0  # played
    assert calls_of_one_run() == 0  # same policy, suite, filter, version: read from the cache
    (tmp_path / "mypolicy.py").write_text(POLICY.format(log=str(log), speed=0.15))
    assert calls_of_one_run() > 0  # the policy's source changed: played again
    assert calls_of_one_run() == 0
