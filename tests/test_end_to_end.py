"""The user's day one, through the real console commands: record -> lerobot-train (with evaluation during
training) -> lerobot-eval -> reload the checkpoint -> the same actions from the same seed."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

BIN = Path(sys.executable).parent
ENV = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), "HF_HUB_OFFLINE": "1", "WANDB_MODE": "disabled"}

ACT_FROM_CHECKPOINT = r"""
import json, sys, torch
from lerobot.utils.import_utils import register_third_party_plugins
register_third_party_plugins()
from lerobot.configs import PreTrainedConfig
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
from lerobot.datasets import LeRobotDataset
path, repo_id, root = sys.argv[1:4]
cfg = PreTrainedConfig.from_pretrained(path)
policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg)
pre, post = make_pre_post_processors(cfg, pretrained_path=path)
frame = LeRobotDataset(repo_id, root=root)[5]
obs = pre({k: frame[k] for k in ("observation.state", "observation.environment_state")})
torch.manual_seed(123)
print(json.dumps([post(policy.select_action(obs)).tolist() for _ in range(3)]))
"""


def sh(*cmd: str, timeout: int = 900) -> tuple[str, str]:
    out = subprocess.run(list(cmd), capture_output=True, text=True, env=ENV, timeout=timeout)
    assert out.returncode == 0, (cmd[0], out.stdout[-3000:], out.stderr[-5000:])
    return out.stdout, out.stderr


def test_record_train_eval_reload(tmp_path):
    data, out = tmp_path / "ring", tmp_path / "train"
    sh(str(BIN / "ddpm-head-record"), "--task", "PointMaze_Ring-v3", "--episodes", "4", "--root", str(data),
       "--repo-id", "local/ring", "--no-progress")  # fmt: skip

    log = "".join(
        sh(
            str(BIN / "lerobot-train"),
            "--policy.type=ddpm_head",
            "--dataset.repo_id=local/ring",
            f"--dataset.root={data}",
            "--env.type=pointmaze",
            "--env.task=PointMaze_Ring-v3",
            "--env_eval_freq=8",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--steps=8",
            "--batch_size=8",
            "--save_freq=8",
            "--num_workers=0",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--policy.mlp_hidden_dim=64",
            f"--output_dir={out}",
        )
    )
    assert "Eval policy at step 8" in log or "eval_s" in log, log[-3000:]
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    assert json.loads((ckpt / "train_config.json").read_text())["env"]["task"] == "PointMaze_Ring-v3"

    eval_dir = tmp_path / "eval"
    sh(str(BIN / "lerobot-eval"), f"--policy.path={ckpt}", "--env.type=pointmaze", "--env.task=PointMaze_Ring-v3",
       "--eval.n_episodes=2", "--eval.batch_size=2", "--policy.device=cpu", "--policy.num_inference_steps=4",
       "--policy.noise_scheduler_type=DDPM", f"--output_dir={eval_dir}")  # fmt: skip
    overall = json.loads((eval_dir / "eval_info.json").read_text())["overall"]
    assert overall["n_episodes"] == 2 and 0.0 <= overall["pc_success"] <= 100.0
    assert overall["video_paths"] and Path(overall["video_paths"][0]).is_file()

    act = [sys.executable, "-c", ACT_FROM_CHECKPOINT, str(ckpt), "local/ring", str(data)]
    first, second = (json.loads(sh(*act)[0].strip().splitlines()[-1]) for _ in range(2))
    assert first == second  # a reloaded checkpoint acts the same from the same seed
    assert len(first) == 3 and all(len(a[0]) == 2 for a in first)
