"""Helpers shared by the tests: small real LeRobotDataset folders and small policy configs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch


def write_toy_dataset(
    root: Path,
    repo_id: str = "local/toy",
    n_episodes: int = 4,
    length: int = 30,
    state_dim: int = 4,
    env_dim: int = 2,
    action_dim: int = 2,
    seed: int = 0,
):
    """A LeRobotDataset v3 of a point that moves toward a goal: state = [x, y, vx, vy], env = goal, action = step.

    Written through LeRobot's `create -> add_frame -> save_episode -> finalize`, so it is a real dataset.
    """
    from lerobot.datasets import LeRobotDataset

    features = {
        "observation.state": {"dtype": "float32", "shape": (state_dim,), "names": [f"s{i}" for i in range(state_dim)]},
        "action": {"dtype": "float32", "shape": (action_dim,), "names": [f"a{i}" for i in range(action_dim)]},
    }
    if env_dim:
        features["observation.environment_state"] = {
            "dtype": "float32",
            "shape": (env_dim,),
            "names": [f"g{i}" for i in range(env_dim)],
        }
    ds = LeRobotDataset.create(repo_id=repo_id, fps=10, features=features, root=root, use_videos=False)
    rng = np.random.default_rng(seed)
    for _ in range(n_episodes):
        pos = rng.uniform(-1, 1, 2).astype(np.float32)
        goal = rng.uniform(-1, 1, 2).astype(np.float32)
        vel = np.zeros(2, np.float32)
        for _ in range(length):
            action = np.clip(2.0 * (goal - pos), -1, 1).astype(np.float32)[:action_dim]
            state = np.concatenate([pos, vel])[:state_dim].astype(np.float32)
            frame = {"observation.state": state, "action": action, "task": "reach the goal"}
            if env_dim:
                frame["observation.environment_state"] = goal[:env_dim]
            ds.add_frame(frame)
            vel = 0.1 * np.pad(action, (0, max(0, 2 - action_dim)))
            pos = (pos + vel).astype(np.float32)
        ds.save_episode()
    ds.finalize()
    return ds


def make_config(**overrides):
    """A small ddpm_head config with state + env-state inputs and a 2-d action (features filled in)."""
    from lerobot.configs.types import FeatureType, PolicyFeature

    from lerobot_ddpm_head import DdpmHeadConfig

    kw = dict(
        device="cpu",
        input_features={
            "observation.state": PolicyFeature(FeatureType.STATE, (4,)),
            "observation.environment_state": PolicyFeature(FeatureType.ENV, (2,)),
        },
        output_features={"action": PolicyFeature(FeatureType.ACTION, (2,))},
        mlp_hidden_dim=64,
        mlp_num_blocks=2,
        diffusion_step_embed_dim=32,
        noise_samples_per_item=1,
    )
    kw.update(overrides)
    return DdpmHeadConfig(**kw)


def make_batch(cfg, batch_size: int = 8, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    batch = {}
    for key, ft in cfg.input_features.items():
        batch[key] = torch.randn(batch_size, cfg.n_obs_steps, *ft.shape, generator=g)
    a = cfg.action_feature.shape[0]
    batch["action"] = torch.rand(batch_size, cfg.horizon, a, generator=g) * 2 - 1
    batch["action_is_pad"] = torch.zeros(batch_size, cfg.horizon, dtype=torch.bool)
    return batch


def save_tiny_act(root: Path, repo_id: str, out: Path, chunk_size: int) -> Path:
    """An untrained, tiny LeRobot ACT policy for a recorded dataset's features, saved with its processors.

    ACT (random init, nothing downloaded) accepts state and any number of cameras, so `lerobot-eval` with it
    proves that a dataset's keys and an env's keys match without training anything.
    """
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.utils.feature_utils import dataset_to_policy_features

    ds = LeRobotDataset(repo_id, root=root)
    feats = dataset_to_policy_features(ds.meta.features)
    feats = {k: f for k, f in feats.items() if k.startswith("observation.") or k == "action"}
    cfg = ACTConfig(
        input_features={k: f for k, f in feats.items() if f.type is not FeatureType.ACTION},
        output_features={k: f for k, f in feats.items() if f.type is FeatureType.ACTION},
        pretrained_backbone_weights=None,  # random init: nothing is downloaded
        dim_model=32,
        n_heads=2,
        dim_feedforward=64,
        n_encoder_layers=1,
        n_decoder_layers=1,
        use_vae=False,
        chunk_size=chunk_size,
        n_action_steps=chunk_size,
        device="cpu",
    )
    pre, post = make_pre_post_processors(cfg, dataset_stats=ds.meta.stats)
    for obj in (ACTPolicy(cfg), pre, post):
        obj.save_pretrained(out)
    return out


# The two-mode toy of tests/test_multimodality.py and tests/test_distillation.py: chunks of HORIZON steps.
MODE, HORIZON = 0.8, 4


def two_mode_batch(n: int, g: torch.Generator) -> dict[str, torch.Tensor]:
    """The two-mode toy: the same observation, followed by a chunk near +MODE or near -MODE with equal odds."""
    side = torch.where(torch.rand(n, 1, 1, generator=g) < 0.5, -1.0, 1.0)
    action = side * MODE + 0.05 * torch.randn(n, HORIZON, 1, generator=g)
    return {
        "observation.state": torch.zeros(n, 1, 2),
        "action": action,
        "action_is_pad": torch.zeros(n, HORIZON, dtype=torch.bool),
    }
