"""`lerobot-train --policy.type=ddpm_head` on tiny camera datasets: each encoder, one camera and two."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

BIN = Path(sys.executable).parent


def write_image_dataset(root: Path, cameras: tuple[str, ...], size: int, n_episodes: int = 2, length: int = 16):
    """A point moving toward a goal, seen by each camera as a bright square on a dark background."""
    from lerobot.datasets import LeRobotDataset

    features = {
        f"observation.images.{cam}": {
            "dtype": "image",
            "shape": (size, size, 3),
            "names": ["height", "width", "channels"],
        }
        for cam in cameras
    }
    features["observation.state"] = {"dtype": "float32", "shape": (2,), "names": ["x", "y"]}
    features["action"] = {"dtype": "float32", "shape": (2,), "names": ["dx", "dy"]}
    ds = LeRobotDataset.create(repo_id="local/img", fps=10, features=features, root=root, use_videos=False)
    rng = np.random.default_rng(0)
    for _ in range(n_episodes):
        pos, goal = rng.uniform(-1, 1, 2).astype(np.float32), rng.uniform(-1, 1, 2).astype(np.float32)
        for _ in range(length):
            action = np.clip(2.0 * (goal - pos), -1, 1).astype(np.float32)
            frame = {"observation.state": pos.copy(), "action": action, "task": "reach"}
            for k, cam in enumerate(cameras):
                img = np.zeros((size, size, 3), np.uint8)
                r, c = ((pos * (1 - 2 * k) + 1) / 2 * (size - 4)).astype(int)  # the second camera sees it mirrored
                img[r : r + 4, c : c + 4] = 255
                frame[f"observation.images.{cam}"] = img
            ds.add_frame(frame)
            pos = (pos + 0.1 * action).astype(np.float32)
        ds.save_episode()
    ds.finalize()
    return root


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    base = tmp_path_factory.mktemp("image_datasets")
    return {
        "front64": write_image_dataset(base / "front64", ("front",), 64),
        "two32": write_image_dataset(base / "two32", ("front", "wrist"), 32),
    }


CASES = {
    "fast_cnn, one camera": ("front64", ["--policy.vision_backbone=fast_cnn"]),
    "resnet18, one camera": ("front64", ["--policy.vision_backbone=resnet18"]),
    "fast_cnn, two cameras, separate encoders": (
        "two32",
        ["--policy.use_separate_rgb_encoder_per_camera=true", "--policy.crop_shape=[28,28]"],
    ),  # fmt: skip
}


@pytest.mark.parametrize("case", list(CASES))
def test_lerobot_train_on_images_leaves_a_checkpoint_that_acts_on_camera_frames(datasets, tmp_path, case):
    name, extra = CASES[case]
    out = subprocess.run(
        [str(BIN / "lerobot-train"), "--policy.type=ddpm_head", "--dataset.repo_id=local/img",
         f"--dataset.root={datasets[name]}", "--steps=3", "--batch_size=4", "--save_freq=3", "--log_freq=1",
         "--num_workers=0", "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.mlp_hidden_dim=64",
         "--policy.spatial_softmax_num_keypoints=8", f"--output_dir={tmp_path / 'out'}", *extra],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert out.returncode == 0, (out.stdout[-2000:], out.stderr[-4000:])
    ckpt = tmp_path / "out" / "checkpoints" / "last" / "pretrained_model"
    config = json.loads((ckpt / "config.json").read_text())
    assert config["vision_backbone"] == ("resnet18" if case.startswith("resnet18") else "fast_cnn")
    cameras = sorted(k for k in config["input_features"] if k.startswith("observation.images."))
    assert cameras == (
        ["observation.images.front", "observation.images.wrist"] if name == "two32" else ["observation.images.front"]
    )

    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadPolicy

    policy = DdpmHeadPolicy.from_pretrained(ckpt)
    assert int(policy.ema_step) == 3
    separate = "--policy.use_separate_rgb_encoder_per_camera=true" in extra
    assert len(policy.model.encoder.rgb_encoders) == (len(cameras) if separate else 1)
    pre, post = make_pre_post_processors(policy.config, pretrained_path=str(ckpt))
    size = 32 if name == "two32" else 64
    obs = pre({"observation.state": torch.tensor([0.1, 0.2]), **{k: torch.rand(3, size, size) for k in cameras}})
    action = post(policy.select_action(obs))
    assert action.shape == (1, 2) and bool(torch.isfinite(action).all())
