"""Scripted experts on real envs (few seeds here; 100-seed figures come from scripts/measure_experts.py)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from lerobot_ddpm_head.envs.configs import config_for_task
from lerobot_ddpm_head.experts import make_expert


def rollout(task, seed, policy=None):
    cfg = config_for_task(task)
    env = cfg.make()
    exp = make_expert(task)
    obs, _ = env.reset(seed=seed)
    exp.reset(env, obs, np.random.default_rng(seed))
    for _ in range(cfg.episode_length):
        obs, _, term, trunc, info = env.step(policy(obs) if policy else exp.act(obs))
        if term or trunc:
            break
    env.close()
    return info["is_success"], exp.info()


@pytest.mark.parametrize(
    "task,seeds",
    [
        ("FetchReach-v4", [0, 1]),
        ("FetchPush-v4", [0, 1, 2]),
        ("FetchPickAndPlace-v4", [0, 1]),
        ("PointMaze_UMaze-v3", [0, 1]),
        ("PointMaze_Medium-v3", [0]),
    ],
)
def test_expert_succeeds(task, seeds):
    assert all(rollout(task, s)[0] for s in seeds)


def test_ring_demonstrations_go_both_ways_and_straight_line_fails():
    sides = set()
    for seed in range(8):
        ok, info = rollout("PointMaze_Ring-v3", seed)
        assert ok
        cols = {c for _, c in info["route"]}
        sides.add("left" if 1 in cols else "right")
    assert sides == {"left", "right"}

    # What a policy averaging the two routes does: head straight for the goal -> stuck on the pillar.
    def straight(obs):
        return np.clip(10 * (obs["environment_state"] - obs["agent_pos"][:2]) - obs["agent_pos"][2:], -1, 1)

    assert not any(rollout("PointMaze_Ring-v3", s, policy=straight)[0] for s in range(2))


@pytest.mark.parametrize("route", ["over", "left", "right"])
def test_every_push_approach_path_succeeds(route):
    from lerobot_ddpm_head.experts.fetch import FetchPushExpert

    cfg = config_for_task("FetchPush-v4")
    env, exp = cfg.make(), FetchPushExpert(routes=(route,))
    obs, _ = env.reset(seed=0)  # side paths succeed ~90% alone (see docs), seed 0 works for all three
    exp.reset(env, obs, np.random.default_rng(0))
    start = obs["agent_pos"][:3].copy()
    heights = []
    for _ in range(cfg.episode_length):
        obs, _, _, _, info = env.step(exp.act(obs))
        if exp.first_route == exp.route and exp.phase == "approach":  # the first approach
            heights.append(obs["agent_pos"][2] - start[2])
    assert info["is_success"] and exp.info()["route"] == route
    assert (max(heights) > 0.05) == (route == "over")  # only the 'over' approach lifts the gripper


def test_missing_expert_is_one_line_error():
    with pytest.raises(ValueError, match="No scripted expert for task 'FetchSlide-v4'") as e:
        make_expert("FetchSlide-v4")
    assert "\n" not in str(e.value)
