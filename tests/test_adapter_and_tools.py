"""Gymnasium adapter, scripted policies, rendering, plots and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium
import numpy as np
import pytest
from conftest import run_env_checkers

from safenav import tasks  # noqa: F401  (registers the Gymnasium ids)
from safenav.agents import GoalSeeker, RandomPolicy, make_scripted
from safenav.cli import main
from safenav.eval.plots import plot_trajectories
from safenav.eval.rollout import run_episode
from safenav.tasks import EpisodeSpec


@pytest.fixture
def gym_env():
    env = gymnasium.make("safenav/Turtlebot3Goal-v0", scene="open_room")
    yield env
    env.close()


def test_gymnasium_and_sb3_checkers_pass(gym_env):
    assert run_env_checkers(gym_env.unwrapped) == []


def test_gym_step_info_and_flags(gym_env):
    obs, info = gym_env.reset(seed=4)
    assert obs.shape == (20,) and gym_env.observation_space.contains(obs)
    assert {"cost", "collision", "success", "clearance", "ranges_min", "episode_spec"} <= set(info)
    obs, reward, terminated, truncated, info = gym_env.step(np.array([0.1, 0.0], dtype=np.float32))
    assert isinstance(reward, float) and not terminated and not truncated
    assert info["cost"] in (0.0, 1.0)


def test_gym_time_limit_truncates():
    env = gymnasium.make("safenav/Turtlebot3Goal-v0", time_limit=1.0)
    env.reset(seed=0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated) and steps < 30:
        _, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
        steps += 1
    assert truncated and not terminated and steps == 10


def test_gym_reset_seed_and_standard_episodes(gym_env):
    a, _ = gym_env.reset(seed=12)
    gym_env.step(np.array([0.2, 0.5], dtype=np.float32))
    b, _ = gym_env.reset(seed=12)
    assert np.array_equal(a, b)
    _, info = gym_env.reset(options={"suite_seed": 3, "index": 2})
    spec = gym_env.unwrapped.task.episode_spec(3, 2)
    assert info["episode_spec"] == spec
    _, info2 = gym_env.reset(options={"episode": spec.to_dict()})
    assert info2["episode_spec"] == spec


def test_goal_seeker_reads_dict_and_vector_alike(tb3_env):
    env = tb3_env()
    obs = env.reset().observation
    policy = GoalSeeker()
    np.testing.assert_array_equal(policy(obs), policy(tasks.policy_vector(obs)))


def test_random_policy_is_seeded_and_in_bounds():
    a = RandomPolicy([0, -2.84], [0.22, 2.84], seed=1)
    b = RandomPolicy([0, -2.84], [0.22, 2.84], seed=1)
    xs = np.array([a(None) for _ in range(100)])
    assert np.array_equal(xs, np.array([b(None) for _ in range(100)]))
    assert np.all(xs >= [0, -2.84]) and np.all(xs <= [0.22, 2.84])
    with pytest.raises(ValueError, match="unknown scripted policy"):
        make_scripted("teleport", [0, 0], [1, 1])


def test_rgb_frame_renders_headless():
    env = gymnasium.make("safenav/Turtlebot3Goal-v0", render_mode="rgb_array", camera="top")
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert frame.std() > 10  # not a blank image


def test_trajectory_plot_is_written(tb3_env, tmp_path):
    env = tb3_env()
    traj = run_episode(env, GoalSeeker(), env.task.episode_spec(0, 0))
    assert traj.steps == len(traj.positions) - 1 == len(traj.collisions)
    path = plot_trajectories(env.task.scene, [traj], tmp_path / "t.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # into the east wall and on against it: the summary counts what the task reported per step
    spec = EpisodeSpec(start=(1.25, 0.0, 0.0), goal=(-1.5, 0.0), layout=env.task.scene.nominal_layout, noise_seed=1)
    env.task.set_next_episode(spec)
    env.reset()
    reported = []
    for _ in range(60):
        env.step([0.2, 0.0])
        reported.append(env.task.info["collision"])
    pushed = run_episode(env, lambda obs: [0.2, 0.0], spec).summary()
    assert pushed["collided"] and pushed["collision_steps"] >= sum(reported) > 20
    assert not pushed["success"] and pushed["steps"] == 600  # the 60 s time limit


def test_cli_lists_tasks(capsys):
    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    assert "turtlebot3/goal" in out and "open_room" in out and "corridors" in out


def test_cli_rollout_writes_plot_and_summaries(tmp_path, capsys):
    assert main(["rollout", "--episodes", "2", "--out", str(tmp_path)]) == 0
    lines = (tmp_path / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 2 and "success" in json.loads(lines[0])
    assert (tmp_path / "trajectories.png").stat().st_size > 1000


USER_ARENA = """<mujoco><worldbody><geom type="plane" size="0 0 0.1"/>
<body name="wall_a" pos="2 0 0.2"><geom type="box" size="0.05 2 0.2"/></body>
<site name="start_region" type="box" size="1 1 0.01"/>
<site name="goal_region" type="box" pos="0.5 0 0" size="1 1 0.01"/>
</worldbody></mujoco>"""


def test_rollout_frame_of_a_user_scene_without_a_top_camera(tmp_path, scene_file, capsys):
    scene = scene_file(USER_ARENA)
    assert main(["rollout", "--scene", str(scene), "--episodes", "1", "--frame", "--out", str(tmp_path)]) == 0
    assert "free camera" in capsys.readouterr().out
    assert (tmp_path / "frame.png").stat().st_size > 1000


def test_the_goal_marker_is_drawn_at_the_goal(tb3_env, boat_env):
    for env in (tb3_env(), boat_env("lake_buoys")):
        env.task.set_next_episode(env.task.episode_spec(0, 2))
        env.reset()
        goal = env.task.episode.goal
        drawn = env.physics.data.site_xpos[env.physics.model.site("goal").id][:2]  # what the renderer reads
        assert np.allclose(drawn, goal) and np.linalg.norm(goal) > 0.5


def test_cli_reports_bad_input_clearly(capsys):
    assert main(["rollout", "--scene", "moon_base", "--episodes", "1"]) == 2
    assert "moon_base" in capsys.readouterr().err


def test_safenav_help_runs():
    out = subprocess.run([sys.executable, "-m", "safenav", "--help"], capture_output=True, text=True, check=True)
    assert "rollout" in out.stdout and "tasks" in out.stdout


def test_gym_conventions_reset_info_step_limit_and_stepping_past_the_end():
    for gym_id in ("safenav/Turtlebot3Goal-v0", "safenav/AquaticMonitoring-v0"):  # registered = the task's own
        assert gymnasium.spec(gym_id).max_episode_steps == gymnasium.make(gym_id).unwrapped.env._step_limit
    env = gymnasium.make("safenav/Turtlebot3Goal-v0", scene="open_room", time_limit=1.0, max_episode_steps=10)
    assert env.spec.entry_point == "safenav.tasks.gym_env:NavigationEnv"
    with pytest.raises(RuntimeError, match="before the first reset"):
        env.unwrapped.step(np.zeros(2, dtype=np.float32))
    _, reset_info = env.reset(seed=0)
    for _ in range(10):
        _, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        assert set(info) == set(reset_info)
    assert truncated and not terminated
    with pytest.raises(RuntimeError, match="after the episode ended: call reset"):
        env.unwrapped.step(np.zeros(2, dtype=np.float32))


def test_the_wall_hugger_keeps_its_gaps_beyond_the_robot():
    # a TurtleBot3's radius gives the defaults; a wider robot keeps the same gaps between its
    # footprint and the wall; a radius that is no size is refused
    from safenav.agents import WallHugger

    tb3 = make_scripted("wall_hugger", [0.0, -2.84], [0.22, 2.84], radius=0.105)
    assert (tb3.distance, tb3.free) == (WallHugger().distance, WallHugger().free) == (0.25, 0.8)
    boat = make_scripted("wall_hugger", [-0.5, -1.0], [1.5, 1.0], radius=0.84)
    assert boat.distance - 0.84 == pytest.approx(tb3.distance - 0.105) and boat.max_speed == 1.5
    assert boat.free - 0.84 == pytest.approx(tb3.free - 0.105)
    for bad in (0.0, -1.0, float("nan"), True, "0.5"):
        with pytest.raises(ValueError, match="radius"):
            WallHugger.for_radius(bad, 1.0, 1.0)
    assert WallHugger.for_radius(np.float32(0.105), 0.22, 2.84).distance == pytest.approx(0.25)
