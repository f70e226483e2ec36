"""scripts/fetch_failures.py: each episode's outcome from the simulator's block and goal, on lerobot-eval's rollouts."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))

import fetch_failures  # noqa: E402
from benchmarking.train import train  # noqa: E402

GOAL = np.array([1.3, 0.75, 0.425])


def _track(block_xy: list[tuple[float, float]], z: list[float] | None = None) -> np.ndarray:
    z = z or [0.425] * len(block_xy)
    return np.array([(x, y, h) for (x, y), h in zip(block_xy, z, strict=True)])


def test_an_untouched_block_a_fallen_block_and_a_missed_goal_are_told_apart():
    gripper = np.tile([1.0, 0.5, 0.6], (3, 1))
    still = _track([(1.2, 0.75)] * 3)
    fallen = _track([(1.2, 0.75), (1.5, 0.75), (1.7, 0.75)], z=[0.425, 0.425, 0.1])
    pushed_away = _track([(1.2, 0.75), (1.1, 0.75), (1.0, 0.75)])
    assert fetch_failures.classify(gripper, still, GOAL, success=False)["outcome"] == "never moved the block"
    assert fetch_failures.classify(gripper, fallen, GOAL, success=False)["outcome"] == "off the table"
    row = fetch_failures.classify(gripper, pushed_away, GOAL, success=False)
    assert row["outcome"] == "moved it, missed the goal"
    assert (row["start_to_goal_m"], row["final_to_goal_m"]) == pytest.approx((0.1, 0.3))
    assert row["block_moved_m"] == pytest.approx(0.2)
    # the env's own success wins whatever happened to the block afterwards
    assert fetch_failures.classify(gripper, fallen, GOAL, success=True)["outcome"] == "success"


@pytest.mark.slow
def test_a_push_policy_from_two_cameras_is_rolled_out_and_every_episode_gets_an_outcome(tmp_path):
    from lerobot_ddpm_head.recording.recorder import record_dataset

    root = tmp_path / "push"
    record_dataset("FetchPush-v4", n_episodes=2, root=root, repo_id="t/push_cams", obs_type="pixels_agent_pos",
                   cameras=("front", "side"), observation_height=32, observation_width=32, episode_length=10,
                   progress=False)  # fmt: skip
    env = {"type": "fetch", "task": "FetchPush-v4", "obs_type": "pixels_agent_pos", "cameras": ["front", "side"],
           "observation_height": 32, "observation_width": 32}  # fmt: skip
    config = tmp_path / "push.json"
    config.write_text(json.dumps({
        "dataset": {"repo_id": "t/push_cams", "root": str(root)}, "env": env,
        "policy": {"type": "ddpm_head", "device": "cpu", "push_to_hub": False, "mlp_hidden_dim": 64,
                   "fast_cnn_channels": [8, 8, 16], "spatial_softmax_num_keypoints": 8},
        "batch_size": 8, "num_workers": 0, "seed": 3, "wandb": {"enable": False},
    }))  # fmt: skip
    out = tmp_path / "run"
    train({"config_path": str(config), "flags": ["--steps=2", "--save_freq=2"], "output_dir": str(out),
           "cache_dir": str(tmp_path / "cache")})  # fmt: skip
    report = tmp_path / "failures.json"
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    args = [str(ckpt), "--config", str(config), "--episodes", "3", "--batch-size", "2", "--out", str(report)]
    assert fetch_failures.main(args) == 0
    result = json.loads(report.read_text())
    assert [r["seed"] for r in result["episodes"]] == [1000, 1001, 1002]
    assert sum(result["counts"].values()) == 3
    for r in result["episodes"]:
        assert r["outcome"] in fetch_failures.OUTCOMES
        assert 0 < r["start_to_goal_m"] < 0.6  # a real Push start: block and goal on the table, apart
