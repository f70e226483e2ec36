"""Env configs: registration with LeRobot, features, import lightness, and one-line errors (no MuJoCo here)."""

import os
import subprocess
import sys

import pytest
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import OBS_ENV_STATE, OBS_STATE

from lerobot_ddpm_head.envs.configs import (
    FetchEnvConfig,
    KitchenEnvConfig,
    PointMazeEnvConfig,
    config_for_task,
)
from lerobot_ddpm_head.envs.mazes import LAYOUTS, RING, validate_maze


def test_import_stays_light_and_types_resolve_in_fresh_process():
    code = (
        "import sys, lerobot_ddpm_head.envs.configs\n"
        "from lerobot.envs.configs import EnvConfig\n"
        "heavy = [m for m in ('mujoco', 'gymnasium_robotics', 'minari') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "print(sorted(set(EnvConfig.get_known_choices()) & {'fetch', 'pointmaze', 'adroit', 'kitchen'}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "['adroit', 'fetch', 'kitchen', 'pointmaze']" in out.stdout


def test_draccus_builds_our_config_from_cli_args():
    from dataclasses import dataclass

    import draccus

    @dataclass
    class Wrapper:
        env: EnvConfig

    cfg = draccus.parse(
        Wrapper,
        args=[
            "--env.type=pointmaze",
            "--env.task=PointMaze_Ring-v3",
            "--env.obs_type=pixels_state",
            "--env.observation_height=64",
        ],
    ).env
    assert isinstance(cfg, PointMazeEnvConfig)
    assert cfg.features["pixels"].shape == (64, 96, 3)
    assert cfg.gym_kwargs["start_cell"] == [1, 2] and cfg.gym_kwargs["goal_cell"] == [3, 2]


@pytest.mark.parametrize(
    "task,n_state,n_env",
    [
        ("FetchReach-v4", 10, 3),
        ("FetchPush-v4", 10, 15),
        ("PointMaze_Ring-v3", 4, 2),
        ("AdroitHandDoor-v1", 27, 12),
        ("AdroitHandRelocate-v1", 30, 9),
        ("FrankaKitchen-v1", 18, 41),
    ],
)
def test_features_match_dataset_features(task, n_state, n_env):
    cfg = config_for_task(task)
    assert cfg.features["agent_pos"].shape == (n_state,)
    assert cfg.features["environment_state"].shape == (n_env,)
    ds = cfg.dataset_features()
    assert ds[OBS_STATE]["shape"] == (n_state,) and len(ds[OBS_STATE]["names"]) == n_state
    assert ds[OBS_ENV_STATE]["shape"] == (n_env,) and len(set(ds[OBS_ENV_STATE]["names"])) == n_env
    assert ds["action"]["shape"] == cfg.features["action"].shape
    assert all(v["dtype"] == "float32" for v in ds.values())
    assert cfg.features_map["agent_pos"] == OBS_STATE and cfg.gym_id == f"ddpm_head/{task}"


def test_vendored_maze_maps_equal_upstream():
    from gymnasium_robotics.envs.maze import maps

    upstream = {
        "PointMaze_UMaze-v3": maps.U_MAZE,
        "PointMaze_Open-v3": maps.OPEN,
        "PointMaze_Medium-v3": maps.MEDIUM_MAZE,
        "PointMaze_Large-v3": maps.LARGE_MAZE,
    }
    for task, grid in upstream.items():
        assert LAYOUTS[task].maze_map == tuple(tuple(1 if v == 1 else 0 for v in row) for row in grid), task


@pytest.mark.parametrize(
    "make,match",
    [
        (lambda: FetchEnvConfig(task="FetchJump-v4"), "Unknown fetch task 'FetchJump-v4'"),
        (lambda: PointMazeEnvConfig(task="PointMaze_Nope-v3"), "Unknown pointmaze task"),
        (lambda: config_for_task("CartPole-v1"), "Unknown task 'CartPole-v1'"),
        (lambda: FetchEnvConfig(obs_type="rgb"), "obs_type='rgb'"),
        (lambda: KitchenEnvConfig(tasks_to_complete=["dishes"]), "tasks_to_complete"),
        (lambda: PointMazeEnvConfig(task="PointMaze_Custom-v3"), "needs a layout"),
        (lambda: validate_maze([[1, 1, 1], [1, 2, 1], [1, 1, 1]]), r"maze_map\[1\]\[1\] = 2"),
        (lambda: validate_maze([[1, 1, 1], [1, 0], [1, 1, 1]]), "different lengths"),
        (lambda: validate_maze(RING.maze_map, [2, 2], [3, 2]), r"start_cell=\[2, 2\] is in a wall"),
        (lambda: validate_maze(RING.maze_map, [1, 2], [9, 2]), "outside the 5x5"),
        (
            lambda: validate_maze([[1, 1, 1, 1, 1], [1, 0, 1, 0, 1], [1, 1, 1, 1, 1]], [1, 1], [1, 3]),
            "cannot be reached",
        ),
    ],
)
def test_bad_input_is_one_line_error(make, match):
    with pytest.raises(ValueError, match=match) as e:
        make()
    assert "\n" not in str(e.value)


def test_custom_layout_through_config():
    cfg = PointMazeEnvConfig(
        task="PointMaze_Custom-v3",
        maze_map=[[1, 1, 1, 1], [1, 0, 0, 1], [1, 1, 1, 1]],
        start_cell=[1, 1],
        goal_cell=[1, 2],
    )
    assert cfg.gym_kwargs["maze_map"][1] == [1, 0, 0, 1]
    assert os.environ.get("MUJOCO_GL") in (None, "egl", "osmesa", "glfw")
