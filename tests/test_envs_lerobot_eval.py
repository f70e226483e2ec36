"""`lerobot-eval --env.type=pointmaze|fetch ...` on our envs with LeRobot's own (untrained) ACT policy."""

import json
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import pytest


@pytest.mark.slow
@pytest.mark.parametrize("env_type,task", [("pointmaze", "PointMaze_Ring-v3"), ("fetch", "FetchPush-v4")])
def test_lerobot_eval_runs_on_our_env(tmp_path, env_type, task):
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.utils.feature_utils import dataset_to_policy_features

    from lerobot_ddpm_head.recording.recorder import record_dataset

    record_dataset(task, n_episodes=2, root=tmp_path / "ds", repo_id="t/ring", progress=False)
    ds = LeRobotDataset("t/ring", root=tmp_path / "ds")
    feats = dataset_to_policy_features(ds.meta.features)
    cfg = ACTConfig(
        input_features={k: f for k, f in feats.items() if f.type is not FeatureType.ACTION},
        output_features={k: f for k, f in feats.items() if f.type is FeatureType.ACTION},
        dim_model=32,
        n_heads=2,
        dim_feedforward=64,
        n_encoder_layers=1,
        n_decoder_layers=1,
        use_vae=False,
        chunk_size=10,
        n_action_steps=10,
        device="cpu",
    )
    policy = ACTPolicy(cfg)
    pre, post = make_pre_post_processors(cfg, dataset_stats=ds.meta.stats)
    out = tmp_path / "policy"
    policy.save_pretrained(out)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    res = subprocess.run(
        [
            str(Path(sys.executable).parent / "lerobot-eval"),
            f"--policy.path={out}",
            f"--env.type={env_type}",
            f"--env.task={task}",
            "--env.episode_length=40",
            "--eval.n_episodes=2",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            f"--output_dir={tmp_path / 'eval'}",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ},
    )
    assert res.returncode == 0, res.stderr[-3000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    agg = info.get("overall", info.get("aggregated", {}))
    assert "pc_success" in json.dumps(info) and agg is not None
    assert list((tmp_path / "eval" / "videos").rglob("*.mp4"))  # lerobot-eval renders our env for videos
