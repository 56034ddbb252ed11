"""Shared fixtures: small scenes written on the fly, environments on shipped scenes."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from safenav import tasks  # noqa: E402

PROBE_SCENE = """
<mujoco model="probe">
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05"/>
    <body name="obstacle_probe" pos="20 0 0.25"><geom type="cylinder" size="{radius} 0.25"/></body>
    <site name="start_region" type="box" pos="0 0 0" size="0.5 0.5 0.01"/>
    <site name="goal_region" type="box" pos="0 0 0" size="3 3 0.01"/>
  </worldbody>
</mujoco>
"""


# what Gymnasium's and SB3's env checkers may say of safenav's envs, and why it is fine: actions
# are in physical units (m/s, rad/s: documented), odometry has no bounds
EXPECTED_CHECKER_ADVICE = (
    "we recommend using a symmetric and normalized space",
    "We recommend you to use a symmetric and normalized Box action space",
    "A Box observation space minimum value is -infinity",
    "A Box observation space maximum value is infinity",
)


def run_env_checkers(env) -> list[str]:
    """Run Gymnasium's and SB3's env checkers; return every warning beyond the expected advice."""
    import warnings

    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True)
    return [str(w.message) for w in caught if not any(a in str(w.message) for a in EXPECTED_CHECKER_ADVICE)]


@pytest.fixture
def probe_scene(tmp_path):
    """An empty floor with one movable cylinder, parked far outside lidar range."""

    def make(radius: float = 0.3):
        path = tmp_path / f"probe_{radius}.xml"
        path.write_text(PROBE_SCENE.format(radius=radius))
        return path

    return make


@pytest.fixture
def scene_file(tmp_path):
    """Write an MJCF string to a file and return its path."""

    def write(text: str, name: str = "scene.xml"):
        path = tmp_path / name
        path.write_text(text)
        return path

    return write


@pytest.fixture
def tb3_env():
    """A TurtleBot3 goal environment factory, noise-free unless asked."""

    def make(scene="open_room", **kwargs):
        kwargs.setdefault("random", 0)
        return tasks.load("turtlebot3", "goal", task_kwargs={"scene": scene, **kwargs})

    return make


@pytest.fixture
def open_water():
    """The shipped lake with nothing within 100 m: for hydrodynamics against closed-form answers."""
    return "open_water"


@pytest.fixture
def boat_env(open_water):
    """Calm-water aquatic drone environments in open water (or a given scene)."""

    def make(scene=None, **kwargs):
        kwargs.setdefault("random", 0)
        kwargs.setdefault("disturbances", "calm")
        kwargs.setdefault("time_limit", 1000.0)
        return tasks.load("aquatic_drone", "monitoring", task_kwargs={"scene": scene or open_water, **kwargs})

    return make
