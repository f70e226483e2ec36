"""Real MuJoCo envs through our wrapper and through LeRobot's own make_env / preprocess_observation."""

import glob
import os
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from lerobot_ddpm_head.envs.configs import config_for_task


@pytest.mark.parametrize(
    "task", ["FetchReach-v4", "FetchPush-v4", "PointMaze_Ring-v3", "AdroitHandPen-v1", "FrankaKitchen-v1"]
)
def test_observation_contract(task):
    cfg = config_for_task(task)
    env = cfg.make()
    obs, info = env.reset(seed=3)
    assert set(obs) == {"agent_pos", "environment_state"} and info["is_success"] is False
    for key in obs:
        assert obs[key].dtype == np.float32 and obs[key].shape == cfg.features[key].shape
        assert env.observation_space[key].contains(obs[key]) or np.isfinite(obs[key]).all()
    obs, _, _, _, info = env.step(env.action_space.sample())
    assert isinstance(info["is_success"], bool)
    assert env.unwrapped.metadata["render_fps"] == cfg.fps or cfg.family == "pointmaze" or cfg.fps == 12
    assert env.get_wrapper_attr("_max_episode_steps") == cfg.episode_length
    env.close()


def test_fetch_mapping_matches_raw_observation():
    cfg = config_for_task("FetchPush-v4")
    env = cfg.make()
    obs, _ = env.reset(seed=0)
    raw = env.get_wrapper_attr("raw_obs")
    np.testing.assert_array_equal(obs["agent_pos"][:3], raw["observation"][:3].astype(np.float32))
    np.testing.assert_array_equal(obs["environment_state"][:3], raw["observation"][3:6].astype(np.float32))
    np.testing.assert_array_equal(obs["environment_state"][-3:], raw["desired_goal"].astype(np.float32))


def test_camera_frame_and_fixed_ring_cells_and_no_leaked_xml():
    before = set(glob.glob(os.path.join(tempfile.gettempdir(), "ant_maze*.xml")))
    cfg = config_for_task("PointMaze_Ring-v3", obs_type="pixels_state", observation_height=48, observation_width=64)
    env = cfg.make()
    maze = env.unwrapped.maze
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        assert obs["pixels"].shape == (48, 64, 3) and obs["pixels"].dtype == np.uint8
        assert obs["pixels"].std() > 5  # an actual image, not a blank buffer
        assert tuple(maze.cell_xy_to_rowcol(obs["agent_pos"][:2])) == (1, 2)
        assert tuple(maze.cell_xy_to_rowcol(obs["environment_state"])) == (3, 2)
    env.close()
    assert set(glob.glob(os.path.join(tempfile.gettempdir(), "ant_maze*.xml"))) <= before


def test_lerobot_make_env_and_preprocess():
    from lerobot.envs.factory import make_env
    from lerobot.envs.utils import preprocess_observation

    cfg = config_for_task("FetchReach-v4", obs_type="pixels_state")
    envs = make_env(cfg, n_envs=2)
    vec = envs["fetch"][0]
    obs, _ = vec.reset(seed=[0, 1])
    batch = preprocess_observation(obs)
    assert batch["observation.state"].shape == (2, 10)
    assert batch["observation.environment_state"].shape == (2, 3)
    assert batch["observation.image"].shape == (2, 3, 96, 96)
    assert list(vec.call("task")) == ["FetchReach-v4", "FetchReach-v4"]
    _, _, _, _, info = vec.step(np.zeros((2, 4), dtype=np.float32))
    assert info["is_success"].shape == (2,)
    vec.close()


def test_pointmaze_terminates_with_success():
    from lerobot_ddpm_head.experts import make_expert

    cfg = config_for_task("PointMaze_Ring-v3")
    env, exp = cfg.make(), make_expert("PointMaze_Ring-v3")
    obs, _ = env.reset(seed=0)
    exp.reset(env, obs, np.random.default_rng(0))
    for t in range(cfg.episode_length):  # noqa: B007  (t is read after the loop)
        obs, _, term, trunc, info = env.step(exp.act(obs))
        if term or trunc:
            break
    assert term and not trunc and info["is_success"] and t < cfg.episode_length - 1
