"""The ready configs in configs/ parse as `lerobot-train --config_path=...` would parse them."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import draccus
import pytest
from lerobot.configs.train import TrainPipelineConfig

import lerobot_ddpm_head  # noqa: F401  (registers the policy and env types)
from lerobot_ddpm_head.configuration_ddpm_head import DdpmHeadConfig

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = sorted((ROOT / "configs").glob("*.json"))


def _main_job():
    spec = importlib.util.spec_from_file_location("main_job", ROOT / "scripts" / "main_job.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_config_parses_as_a_train_pipeline_config(path):
    cfg = draccus.parse(config_class=TrainPipelineConfig, config_path=str(path), args=[])
    assert isinstance(cfg.policy, DdpmHeadConfig)
    # the file is named after the task it trains, "-pixels" when it trains from the cameras only
    assert cfg.env is not None and path.stem in (cfg.env.task, f"{cfg.env.task}-pixels")
    assert (cfg.env.obs_type == "pixels_agent_pos") == path.stem.endswith("-pixels")
    assert cfg.policy.n_action_steps <= cfg.policy.horizon - cfg.policy.n_obs_steps + 1
    assert cfg.eval.n_episodes == 50 and cfg.steps > 0
    raw = json.loads(path.read_text())
    assert raw["dataset"]["root"] == f"data/{raw['dataset']['repo_id'].split('/')[-1]}"  # where the main job records


def test_main_job_default_and_demo_counts_name_existing_configs():
    job = _main_job()  # job.TASKS is the same glob of configs/, so only what is written by hand is checked
    assert job.DEFAULT_TASK in job.TASKS
    assert set(job.DEMOS) <= set(job.TASKS), "a demonstration count for a task without a config"
    assert set(job.RECORD_EXTRA) <= set(job.TASKS), "recorder flags for a task without a config"
    for task, extra in job.RECORD_EXTRA.items():  # the recorder takes them
        from lerobot_ddpm_head.recording.cli import build_parser

        env = json.loads((ROOT / "configs" / f"{task}.json").read_text())["env"]
        build_parser().parse_args(["--task", env["task"], *job.record_flags(env), *extra])
    for task in job.TASKS:  # camera configs record lossless video (AV1 moves their few-pixel markers)
        env = json.loads((ROOT / "configs" / f"{task}.json").read_text())["env"]
        if env.get("obs_type") == "pixels_agent_pos":
            extra = job.RECORD_EXTRA.get(task, [])
            assert "--video-codec" in extra and extra[extra.index("--video-codec") + 1] == "lossless", task


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_main_job_records_what_the_config_observes(path):
    from lerobot_ddpm_head.recording.cli import build_parser

    env = json.loads(path.read_text())["env"]
    flags = _main_job().record_flags(env)
    args = build_parser().parse_args(["--task", env["task"], *flags])
    assert (args.obs_type or "state") == env.get("obs_type", "state")
    if args.obs_type is not None:
        assert (args.height, args.width) == (env.get("observation_height", 96), env.get("observation_width", 96))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.stem)
def test_main_job_evaluates_in_the_env_the_config_trains_in(path):
    from lerobot_ddpm_head.envs.configs import config_for_task

    raw = json.loads(path.read_text())
    flags = _main_job().eval_env_flags(raw["env"])  # parsed below as lerobot-eval parses --env.<field>=
    env = draccus.parse(
        config_class=type(config_for_task(raw["env"]["task"])),
        args=[f"--task={raw['env']['task']}", *[f.replace("--env.", "--") for f in flags]],
    )
    trained = draccus.parse(config_class=TrainPipelineConfig, config_path=str(path), args=[]).env
    assert (env.obs_type, env.observation_height, env.observation_width) == (
        trained.obs_type,
        trained.observation_height,
        trained.observation_width,
    )
    assert env.cameras == trained.cameras
