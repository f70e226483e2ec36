"""The real `lerobot-train` CLI trains ddpm_head on a real (tiny) LeRobotDataset and leaves a loadable checkpoint."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

BIN = Path(sys.executable).parent


def lerobot_train(*args: str, timeout: int = 600) -> subprocess.CompletedProcess:
    out = subprocess.run([str(BIN / "lerobot-train"), *args], capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, (out.stdout[-2000:], out.stderr[-4000:])
    return out


@pytest.mark.parametrize("discovery", ["auto", "discover_packages_path"])
def test_lerobot_train_finishes_and_the_checkpoint_loads(toy_dataset, tmp_path, discovery):
    repo_id, root = toy_dataset
    extra = ["--policy.discover_packages_path=lerobot_ddpm_head"] if discovery != "auto" else []
    lerobot_train(
        "--policy.type=ddpm_head",
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}",
        "--steps=6",
        "--batch_size=8",
        "--save_freq=6",
        "--log_freq=3",
        "--num_workers=0",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        "--policy.mlp_hidden_dim=64",
        f"--output_dir={tmp_path / 'out'}",
        *extra,
    )
    ckpt = tmp_path / "out" / "checkpoints" / "last" / "pretrained_model"
    config = json.loads((ckpt / "config.json").read_text())
    assert config["type"] == "ddpm_head" and config["mlp_hidden_dim"] == 64
    for name in ("model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json", "train_config.json"):
        assert (ckpt / name).is_file(), name

    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadPolicy

    policy = DdpmHeadPolicy.from_pretrained(ckpt)
    assert int(policy.ema_step) == 6  # LeRobot's trainer called our update() after every optimiser step
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(ckpt))
    obs = pre(
        {
            "observation.state": torch.tensor([0.1, 0.2, 0.0, 0.0]),
            "observation.environment_state": torch.tensor([0.5, -0.5]),
        }
    )
    action = post(policy.select_action(obs))
    assert action.shape == (1, 2) and bool(torch.isfinite(action).all())
