"""Publishing, tested up to the HTTP boundary: HfApi is the one thing replaced (by a local fake Hub).

The fake `upload_folder` lays the uploaded files out as a Hub cache snapshot; loading from it with
HF_HUB_OFFLINE=1 through `--policy.path=user/name`-style ids must give the same actions as the local folder.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from helpers import make_config

from lerobot_ddpm_head.hub import main as push_main
from lerobot_ddpm_head.hub import push_checkpoint
from lerobot_ddpm_head.modeling_ddpm_head import DdpmHeadPolicy
from lerobot_ddpm_head.processor_ddpm_head import make_ddpm_head_pre_post_processors

COMMIT = "0123456789abcdef0123456789abcdef01234567"


class FakeHub:
    """Records create_repo/upload_folder calls and writes uploads as a huggingface_hub cache snapshot."""

    def __init__(self, cache: Path):
        self.cache, self.uploads, self.repos = cache, [], []

    def create_repo(self, repo_id, private=None, exist_ok=False, **kw):
        self.repos.append((repo_id, private))
        return SimpleNamespace(repo_id=repo_id)

    def upload_folder(self, repo_id, folder_path, allow_patterns=None, ignore_patterns=None, **kw):
        folder = Path(folder_path)
        files = sorted(
            p.relative_to(folder).as_posix()
            for p in folder.rglob("*")
            if p.is_file() and (allow_patterns is None or any(p.match(pat) for pat in allow_patterns))
        )
        self.uploads.append(
            {
                "repo_id": repo_id,
                "files": files,
                "kw": kw,
                "readme": (folder / "README.md").read_text() if (folder / "README.md").exists() else None,
            }
        )
        repo_dir = self.cache / f"models--{repo_id.replace('/', '--')}"
        snap = repo_dir / "snapshots" / COMMIT
        for rel in files:
            (snap / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(folder / rel, snap / rel)
        (repo_dir / "refs").mkdir(parents=True, exist_ok=True)
        (repo_dir / "refs" / "main").write_text(COMMIT)
        return SimpleNamespace(
            commit_url=f"https://hub.invalid/{repo_id}/commit/{COMMIT}",
            repo_url=SimpleNamespace(url=f"https://hub.invalid/{repo_id}"),
        )


@pytest.fixture
def checkpoint(tmp_path):
    """A pretrained_model folder as lerobot-train writes it: config, weights, processors, train config."""
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig

    from lerobot_ddpm_head.envs.configs import PointMazeEnvConfig

    cfg = make_config()
    policy = DdpmHeadPolicy(cfg)
    torch.nn.init.normal_(policy.ema_model.denoiser.out.weight, std=0.1)
    stats = {
        "observation.state": {"min": -torch.ones(4), "max": torch.ones(4)},
        "observation.environment_state": {"min": -torch.ones(2), "max": torch.ones(2)},
        "action": {"min": -2 * torch.ones(2), "max": 2 * torch.ones(2)},
    }
    pre, post = make_ddpm_head_pre_post_processors(cfg, stats)
    ckpt = tmp_path / "pretrained_model"
    policy.save_pretrained(ckpt)
    pre.save_pretrained(ckpt)
    post.save_pretrained(ckpt)
    train = TrainPipelineConfig(
        dataset=DatasetConfig(repo_id="me/ring"), policy=cfg, env=PointMazeEnvConfig(task="PointMaze_Ring-v3"), steps=7
    )
    train.save_pretrained(ckpt)
    return ckpt, policy, train


LOAD_AND_ACT = r"""
import json, sys, torch
from lerobot.utils.import_utils import register_third_party_plugins
register_third_party_plugins()
from lerobot.configs import PreTrainedConfig
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
path = sys.argv[1]
cfg = PreTrainedConfig.from_pretrained(path)
policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg)
pre, post = make_pre_post_processors(cfg, pretrained_path=path)
obs = pre({"observation.state": torch.tensor([0.3, -0.2, 0.0, 0.1]), "observation.environment_state": torch.tensor([0.5, 0.5])})
torch.manual_seed(0)
print(json.dumps(post(policy.select_action(obs)).tolist()))
"""


def _act(path: str, env: dict) -> list:
    out = subprocess.run(
        [sys.executable, "-c", LOAD_AND_ACT, path], capture_output=True, text=True, env=env, timeout=300
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_push_uploads_the_checkpoint_with_a_card_and_loads_back_offline(checkpoint, tmp_path, monkeypatch):
    ckpt, policy, _ = checkpoint
    eval_dir = tmp_path / "eval"
    eval_dir.mkdir()
    (eval_dir / "eval_info.json").write_text(json.dumps({"overall": {"pc_success": 96.0, "n_episodes": 50}}))
    before = sorted(p.name for p in ckpt.iterdir())
    hub = FakeHub(tmp_path / "hub_cache")
    push_checkpoint(ckpt, "me/ddpm_head_ring", eval_info=eval_dir, api=hub)

    assert sorted(p.name for p in ckpt.iterdir()) == before  # the user's folder is untouched
    (upload,) = hub.uploads
    assert upload["files"] == sorted(
        [
            "README.md",
            "config.json",
            "eval_info.json",
            "model.safetensors",
            "policy_postprocessor.json",
            "policy_postprocessor_step_0_unnormalizer_processor.safetensors",
            "policy_preprocessor.json",
            "policy_preprocessor_step_3_normalizer_processor.safetensors",
            "train_config.json",
        ]
    )
    card = upload["readme"]
    for fact in (
        "library_name: lerobot",
        "`squaredcos_cap_v2`",
        "`sample`",
        "DDIM, 10 steps",
        "residual MLP",
        "me/ring",
        "PointMaze_Ring-v3",
        "**96.0%** over 50 episodes",
        "value: 96.0",
        "lerobot-eval --policy.path=me/ddpm_head_ring --env.type=pointmaze --env.task=PointMaze_Ring-v3",
    ):
        assert fact in card, fact

    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_HUB_CACHE": str(hub.cache)}
    assert _act("me/ddpm_head_ring", env) == _act(str(ckpt), env)  # the same actions from the Hub-style cache


def test_push_refuses_what_is_not_a_ddpm_head_checkpoint(tmp_path, checkpoint, capsys):
    ckpt, _, _ = checkpoint
    with pytest.raises(SystemExit) as e:
        push_main([str(tmp_path / "nope"), "--repo-id", "me/x"])
    assert e.value.code == 2 and "is not a checkpoint folder (no config.json)" in capsys.readouterr().err
    other = tmp_path / "other"
    shutil.copytree(ckpt, other)
    cfg = json.loads((other / "config.json").read_text())
    (other / "config.json").write_text(json.dumps({**cfg, "type": "act"}))
    with pytest.raises(ValueError, match="holds a 'act' policy, not ddpm_head"):
        push_checkpoint(other, "me/x", api=FakeHub(tmp_path / "c"))
    (ckpt / "policy_preprocessor.json").unlink()
    with pytest.raises(FileNotFoundError, match="lacks policy_preprocessor.json"):
        push_checkpoint(ckpt, "me/x", api=FakeHub(tmp_path / "c"))


def test_lerobot_train_end_push_uses_our_model_card(checkpoint, tmp_path, monkeypatch):
    """What `lerobot-train --policy.push_to_hub=true` runs at the end: LeRobot's push_model_to_hub."""
    _, policy, train = checkpoint
    hub = FakeHub(tmp_path / "hub_cache")
    import lerobot.policies.pretrained as pretrained

    monkeypatch.setattr(pretrained, "HfApi", lambda *a, **k: hub)
    policy.config.repo_id = "me/ring_policy"
    policy.push_model_to_hub(train)
    (upload,) = hub.uploads
    assert {"README.md", "config.json", "model.safetensors", "train_config.json"} <= set(upload["files"])
    assert "# me/ring_policy: a `ddpm_head` diffusion policy" in upload["readme"]
    assert "steps 7" in upload["readme"] and "Not evaluated at upload time." in upload["readme"]
