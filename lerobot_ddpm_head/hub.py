"""Publishing a ddpm_head checkpoint to the Hugging Face Hub: the model card and a push command.

``lerobot-train ... --policy.push_to_hub=true --policy.repo_id=user/name`` pushes through LeRobot's own
``push_model_to_hub``, which asks the policy for its card (:func:`model_card` via
``DdpmHeadPolicy.generate_model_card``). ``ddpm-head-push`` pushes an existing checkpoint folder, with the
``eval_info.json`` that ``lerobot-eval`` wrote attached to the card. Both end in ``HfApi.upload_folder``,
the one call that needs the network.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from pathlib import Path
from typing import Any

# What a checkpoint folder (`.../checkpoints/<step>/pretrained_model`) holds that a Hub repo needs.
UPLOAD_PATTERNS = ["*.safetensors", "*.json", "*.md"]


def _network_summary(cfg) -> str:
    if cfg.denoiser_type == "unet":
        return (
            f"FiLM-conditioned temporal U-Net (Diffusion Policy), down_dims={list(cfg.down_dims)}, "
            f"kernel_size={cfg.kernel_size}"
        )
    return f"FiLM-conditioned residual MLP, {cfg.mlp_num_blocks} blocks of width {cfg.mlp_hidden_dim}"


def _success(eval_info: dict | None) -> float | None:
    if not eval_info:
        return None
    overall = eval_info.get("overall", eval_info)
    value = overall.get("pc_success")
    return None if value is None else float(value)


def model_card(
    cfg,
    *,
    repo_id: str | None = None,
    dataset_repo_id: str | None = None,
    env_type: str | None = None,
    env_task: str | None = None,
    eval_info: dict | None = None,
    n_params: int | None = None,
    train: dict[str, Any] | None = None,
) -> str:
    """The README.md of a pushed ddpm_head checkpoint: what the policy is, how it did, how to evaluate it."""
    repo = repo_id or cfg.repo_id or "<user>/<name>"
    steps = cfg.effective_num_inference_steps
    sampler = f"{cfg.noise_scheduler_type}, {steps} steps ({cfg.timestep_spacing} spacing"
    sampler += f", eta={cfg.eta})" if cfg.noise_scheduler_type == "DDIM" else f", {cfg.ddpm_variance} variance)"
    success = _success(eval_info)
    n_episodes = (eval_info or {}).get("overall", {}).get("n_episodes") if eval_info else None
    inputs = ", ".join(f"`{k}` {list(ft.shape)}" for k, ft in (cfg.input_features or {}).items()) or "-"
    outputs = ", ".join(f"`{k}` {list(ft.shape)}" for k, ft in (cfg.output_features or {}).items()) or "-"

    front = ["---", "library_name: lerobot", "pipeline_tag: robotics", "license: apache-2.0", "tags:"]
    front += [f"- {t}" for t in ["robotics", "lerobot", "ddpm_head", "diffusion-policy", *(cfg.tags or [])]]
    if dataset_repo_id:
        front += ["datasets:", f"- {dataset_repo_id}"]
    if success is not None and env_task:
        front += [
            "model-index:", f"- name: {repo}", "  results:", "  - task:", "      type: robotics",
            "    dataset:", f"      name: {env_task}", f"      type: {env_type or 'env'}",
            "    metrics:", "    - type: success_rate", f"      value: {success:.1f}", "      name: success (%)",
        ]  # fmt: skip
    front.append("---")

    env_flags = (
        f" --env.type={env_type} --env.task={env_task}"
        if env_type and env_task
        else " --env.type=<type> --env.task=<task>"
    )
    lines = [
        *front,
        "",
        f"# {repo}: a `ddpm_head` diffusion policy",
        "",
        "A [LeRobot](https://github.com/huggingface/lerobot) policy whose action head is a denoising diffusion model "
        "(written from scratch in `lerobot_policy_ddpm_head`): it samples a chunk of future actions by denoising "
        "pure noise, conditioned on the observation.",
        "",
        "| | |",
        "|---|---|",
        f"| noise schedule | `{cfg.beta_schedule}`, {cfg.num_train_timesteps} training steps |",
        f"| prediction target | `{cfg.prediction_type}` |",
        f"| sampler | {sampler} |",
        f"| network | {_network_summary(cfg)}" + (f", {n_params / 1e6:.2f} M parameters |" if n_params else " |"),
        f"| chunk | horizon {cfg.horizon}, n_obs_steps {cfg.n_obs_steps}, n_action_steps {cfg.n_action_steps} |",
        f"| guidance | scale {cfg.guidance_scale}, condition dropout {cfg.condition_dropout_prob} ({cfg.guidance_condition}) |",
        f"| EMA | {'decay ' + str(cfg.ema_decay) if cfg.use_ema else 'off'} |",
        f"| inputs | {inputs} |",
        f"| outputs | {outputs} |",
        f"| dataset | {dataset_repo_id or '-'} |",
        f"| task | {env_task or '-'} |",
    ]
    if train:
        lines.append("| training | " + ", ".join(f"{k} {v}" for k, v in train.items() if v is not None) + " |")
    if cfg.distill_teacher_path:
        lines.append(
            f"| distilled | a {cfg.num_inference_steps}-step student of `{cfg.distill_teacher_path}` (its DDIM-"
            f"{cfg.distill_teacher_steps} end points), {cfg.distill_train_steps} distillation steps; samples with DDIM "
            "in 1 or 2 steps only |"
        )
    lines += ["", "## Evaluation", ""]
    if success is not None:
        lines.append(f"Success rate: **{success:.1f}%**" + (f" over {n_episodes} episodes" if n_episodes else "") + ".")
    else:
        lines.append("Not evaluated at upload time.")
    lines += [
        "",
        "Evaluate it yourself (after `pip install lerobot_policy_ddpm_head`):",
        "",
        "```bash",
        f"lerobot-eval --policy.path={repo}{env_flags} --eval.n_episodes=50",
        *(
            [
                "# a distilled student samples in one network call (the default) or two:",
                f"lerobot-eval --policy.path={repo}{env_flags} --policy.num_inference_steps=2",
            ]
            if cfg.distill_teacher_path
            else [
                "# sampler settings can be changed without retraining:",
                f"lerobot-eval --policy.path={repo}{env_flags} --policy.noise_scheduler_type=DDIM --policy.num_inference_steps=5",
            ]
        ),  # fmt: skip
        "```",
        "",
    ]
    return "\n".join(lines)


def push_checkpoint(
    checkpoint: str | Path,
    repo_id: str,
    *,
    eval_info: str | Path | None = None,
    private: bool | None = None,
    token: str | None = None,
    api=None,
) -> str:
    """Upload a `pretrained_model` folder to `repo_id`, with a model card and (optionally) its eval result.

    The checkpoint folder is not modified: the card is written into a temporary copy. Returns the commit URL.
    """
    from huggingface_hub import HfApi

    from lerobot_ddpm_head.configuration_ddpm_head import DdpmHeadConfig

    ckpt = Path(checkpoint)
    if (ckpt / "pretrained_model").is_dir():
        ckpt = ckpt / "pretrained_model"
    config_file = ckpt / "config.json"
    if not config_file.is_file():
        raise FileNotFoundError(
            f"{ckpt} is not a checkpoint folder (no config.json); pass e.g. outputs/train/<run>/checkpoints/last/pretrained_model."
        )
    policy_type = json.loads(config_file.read_text()).get("type")
    if policy_type != "ddpm_head":
        raise ValueError(f"{ckpt} holds a '{policy_type}' policy, not ddpm_head; push it with LeRobot's own tools.")
    for needed in ("model.safetensors", "policy_preprocessor.json", "policy_postprocessor.json"):
        if not (ckpt / needed).is_file():
            raise FileNotFoundError(
                f"{ckpt} lacks {needed}: push the whole pretrained_model folder that lerobot-train saved."
            )
    info = None
    if eval_info is not None:
        info_path = Path(eval_info)
        if info_path.is_dir():
            info_path = info_path / "eval_info.json"
        if not info_path.is_file():
            raise FileNotFoundError(
                f"--eval-info {eval_info}: no eval_info.json there (lerobot-eval writes it to its --output_dir)."
            )
        info = json.loads(info_path.read_text())

    cfg = DdpmHeadConfig.from_pretrained(ckpt)
    train_cfg = json.loads((ckpt / "train_config.json").read_text()) if (ckpt / "train_config.json").is_file() else {}
    env = train_cfg.get("env") or {}
    card = model_card(
        cfg,
        repo_id=repo_id,
        dataset_repo_id=(train_cfg.get("dataset") or {}).get("repo_id"),
        env_type=env.get("type"),
        env_task=env.get("task"),
        eval_info=info,
        train={
            "steps": train_cfg.get("steps"),
            "batch_size": train_cfg.get("batch_size"),
            "seed": train_cfg.get("seed"),
        },
    )
    api = api or HfApi(token=token)
    repo_id = api.create_repo(repo_id=repo_id, private=private, exist_ok=True).repo_id
    with tempfile.TemporaryDirectory() as tmp:
        staged = Path(tmp) / "upload"
        shutil.copytree(ckpt, staged)
        (staged / "README.md").write_text(card)
        if info is not None:
            (staged / "eval_info.json").write_text(json.dumps(info, indent=2))
        commit = api.upload_folder(
            repo_id=repo_id,
            repo_type="model",
            folder_path=staged,
            commit_message="Upload ddpm_head policy" + (" with evaluation" if info else ""),
            allow_patterns=UPLOAD_PATTERNS,
        )
    return str(getattr(commit, "commit_url", commit))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="ddpm-head-push",
        description="Push a ddpm_head checkpoint folder to the Hugging Face Hub, with a model card and its eval result.",
    )
    parser.add_argument("checkpoint", help="the pretrained_model folder (or the checkpoint folder above it)")
    parser.add_argument("--repo-id", required=True, help="target model repo, e.g. me/ddpm_head_ring")
    parser.add_argument("--eval-info", help="eval_info.json written by lerobot-eval (or its --output_dir)")
    parser.add_argument("--private", action="store_true", help="create the repo private")
    args = parser.parse_args(argv)
    try:
        url = push_checkpoint(args.checkpoint, args.repo_id, eval_info=args.eval_info, private=args.private or None)
    except (FileNotFoundError, ValueError) as e:
        parser.exit(2, f"ddpm-head-push: error: {e}\n")
    print(f"pushed {args.checkpoint} -> {args.repo_id}: {url}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
